// XDMF documents: the structure xdmf.hpp promises, checked on the text (which
// grids, which frame each HyperSlab selects, dimensions, origin and spacing),
// well-formed XML (by Python's parser, where /usr/bin/python3 is at hand), the
// atomic write and the sidecar names. That ParaView reads the documents is
// tests/paraview_check.py's part.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>

#include "granflow/xdmf.hpp"

namespace granflow::xdmf {
namespace {

std::size_t occurrences(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// 3 particle frames of 5 grains, 2 field frames on a 4 x 3 grid from (-1, 2).
Content sample_content() {
  Content c;
  c.h5_file = "run.h5";
  c.particles.grains = 5;
  c.particles.times = {0.0, 0.1, 1.0 / 3.0};
  FieldSeries f;
  f.name = "fields";
  f.grid.x0 = -1.0;
  f.grid.dx = 2.0;
  f.grid.y0 = 2.0;
  f.grid.dy = 2.0;
  f.grid.nx = 4;
  f.grid.ny = 3;
  f.z0 = 0.5;
  f.depth = 20.0;
  f.arrays = {{"ux", "/fields/ux/value"}, {"T", "/fields/T/value"}};
  f.times = {0.0, 0.25};
  c.fields.push_back(f);
  return c;
}

TEST(Xdmf, EmptyContentIsADomainWithoutGrids) {
  const std::string doc = document(Content{});
  EXPECT_NE(doc.find("<Xdmf Version=\"2.0\">"), std::string::npos);
  EXPECT_NE(doc.find("<Domain>"), std::string::npos);
  EXPECT_EQ(doc.find("<Grid"), std::string::npos);
}

TEST(Xdmf, ParticleFramesSelectTheirRowOfEachDataset) {
  const std::string doc = document(sample_content());
  EXPECT_EQ(occurrences(doc, "CollectionType=\"Temporal\""), 2u);
  EXPECT_EQ(occurrences(doc, "<Grid Name=\"particles\" GridType=\"Uniform\">"), 3u);
  // Times exact to the last digit.
  EXPECT_NE(doc.find("<Time Value=\"0.33333333333333331\"/>"), std::string::npos);
  EXPECT_NE(doc.find("<Time Value=\"0.10000000000000001\"/>"), std::string::npos);
  EXPECT_EQ(occurrences(doc,
                        "TopologyType=\"Polyvertex\" NumberOfElements=\"5\" "
                        "NodesPerElement=\"1\""),
            3u);
  // Position, velocity and angular velocity, one slab each per frame: row f of F x N x 3.
  for (const char* start : {">0 0 0 1 1 1 1 5 3<", ">1 0 0 1 1 1 1 5 3<", ">2 0 0 1 1 1 1 5 3<"})
    EXPECT_EQ(occurrences(doc, start), 3u) << start;
  EXPECT_EQ(occurrences(doc,
                        "Dimensions=\"3 5 3\" NumberType=\"Float\" Precision=\"8\" "
                        "Format=\"HDF\">run.h5:/particles/all/position/value<"),
            3u);
  EXPECT_EQ(occurrences(doc, "run.h5:/particles/all/velocity/value<"), 3u);
  EXPECT_EQ(occurrences(doc, "run.h5:/particles/all/angular_velocity/value<"), 3u);
  EXPECT_EQ(occurrences(doc, "<Attribute Name=\"radius\""), 3u);
  EXPECT_EQ(occurrences(doc, "Function=\"0.5 * $0\""), 3u);
  EXPECT_EQ(occurrences(doc,
                        "Dimensions=\"5\" NumberType=\"Int\" Precision=\"4\" "
                        "Format=\"HDF\">run.h5:/particles/all/species<"),
            3u);
  EXPECT_EQ(occurrences(doc,
                        "Dimensions=\"5\" NumberType=\"Int\" Precision=\"8\" "
                        "Format=\"HDF\">run.h5:/particles/all/id<"),
            3u);
}

TEST(Xdmf, FieldFramesAreCellDataOnABinGridOneCellDeep) {
  const std::string doc = document(sample_content());
  EXPECT_EQ(occurrences(doc, "<Grid Name=\"fields\" GridType=\"Uniform\">"), 2u);
  EXPECT_EQ(occurrences(doc, "TopologyType=\"3DCoRectMesh\" Dimensions=\"2 4 5\""), 2u);
  // Origin and spacing in z, y, x order.
  EXPECT_EQ(occurrences(doc, "Format=\"XML\">0.5 2 -1</DataItem>"), 2u);
  EXPECT_EQ(occurrences(doc, "Format=\"XML\">20 2 2</DataItem>"), 2u);
  EXPECT_EQ(occurrences(doc, "<Attribute Name=\"ux\" AttributeType=\"Scalar\" Center=\"Cell\">"),
            2u);
  EXPECT_EQ(occurrences(doc, "<Attribute Name=\"T\" AttributeType=\"Scalar\" Center=\"Cell\">"),
            2u);
  EXPECT_EQ(occurrences(doc, "ItemType=\"HyperSlab\" Dimensions=\"1 3 4\""), 4u);
  EXPECT_EQ(occurrences(doc, ">1 0 0 1 1 1 1 3 4<"), 2u);  // ux and T of frame 1
  EXPECT_EQ(occurrences(doc,
                        "Dimensions=\"2 3 4\" NumberType=\"Float\" Precision=\"8\" "
                        "Format=\"HDF\">run.h5:/fields/ux/value<"),
            2u);
}

TEST(Xdmf, CollectionsWithoutFramesOrGrainsAreLeftOut) {
  Content c = sample_content();
  c.particles.grains = 0;
  c.fields[0].times.clear();
  const std::string doc = document(c);
  EXPECT_EQ(doc.find("<Grid"), std::string::npos);
}

TEST(Xdmf, FileNamesAreEscaped) {
  Content c = sample_content();
  c.h5_file = "a&b<c>.h5";
  const std::string doc = document(c);
  EXPECT_EQ(doc.find("a&b"), std::string::npos);
  EXPECT_NE(doc.find("a&amp;b&lt;c&gt;.h5:/particles/all/position/value"), std::string::npos);
}

TEST(Xdmf, DocumentIsWellFormedXml) {
  if (std::system("/usr/bin/python3 -c 'import xml.etree.ElementTree' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "/usr/bin/python3 not available";
  Content c = sample_content();
  c.h5_file = "a&b.h5";
  const std::string path =
      ::testing::TempDir() + "granflow_xdmf_wellformed_" + std::to_string(::getpid()) + ".xdmf";
  write_atomically(path, document(c));
  const std::string command =
      "/usr/bin/python3 -c \"import sys, xml.etree.ElementTree as E; "
      "r = E.parse(sys.argv[1]).getroot(); "
      "g = r.find('Domain').findall('Grid'); "
      "sys.exit(0 if [x.get('Name') for x in g] == ['particles', 'fields'] and "
      "len(g[0].findall('Grid')) == 3 and len(g[1].findall('Grid')) == 2 else 1)\" " +
      path;
  EXPECT_EQ(std::system(command.c_str()), 0) << command;
  std::remove(path.c_str());
}

TEST(Xdmf, WriteAtomicallyReplacesTheFileAndLeavesNoTemporary) {
  const std::string path =
      ::testing::TempDir() + "granflow_xdmf_atomic_" + std::to_string(::getpid()) + ".xdmf";
  write_atomically(path, "first");
  EXPECT_EQ(read_text(path), "first");
  write_atomically(path, "second, longer");
  EXPECT_EQ(read_text(path), "second, longer");
  EXPECT_NE(::access(path.c_str(), F_OK), -1);
  EXPECT_EQ(::access((path + ".tmp").c_str(), F_OK), -1);
  std::remove(path.c_str());
}

TEST(Xdmf, WriteAtomicallyToAMissingFolderThrowsNamingThePath) {
  const std::string bad = "/nonexistent-granflow-dir/run.xdmf";
  try {
    write_atomically(bad, "x");
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(bad), std::string::npos) << e.what();
  }
}

TEST(Xdmf, SidecarPathsReplaceTheH5Extension) {
  EXPECT_EQ(sidecar_path("out/run.h5"), "out/run.xdmf");
  EXPECT_EQ(sidecar_path("out/run.h5", ".average.xdmf"), "out/run.average.xdmf");
  EXPECT_EQ(sidecar_path("run"), "run.xdmf");
  EXPECT_EQ(sidecar_path("run.hdf5"), "run.hdf5.xdmf");
  EXPECT_EQ(file_name("out/sub/run.h5"), "run.h5");
  EXPECT_EQ(file_name("run.h5"), "run.h5");
}

}  // namespace
}  // namespace granflow::xdmf
