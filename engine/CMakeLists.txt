# granflow_engine: the DEM library. No gRPC and no protobuf in it.
add_library(granflow_engine
  src/world.cpp
  src/scene.cpp
  src/scene_measure.cpp
  src/scene_fields.cpp
  src/assemble.cpp
  src/neighbor.cpp
  src/simulation.cpp
  src/guard.cpp
  src/accuracy.cpp
  src/health.cpp
  src/random_fill.cpp
  src/h5md/writer.cpp
  src/h5md/hdf5_helpers.cpp
  src/h5md/rows.cpp
  src/h5md/sidecar.cpp
  src/h5md/resume.cpp
  src/channel.cpp
  src/channel_geometry.cpp
  src/measure/bed.cpp
  src/sphere_set.cpp
  src/layout.cpp
  src/simulation_state.cpp
  src/state_io.cpp
  src/measure/stair_model.cpp
  src/measure/exponential_fit.cpp
  src/measure/fields.cpp
  src/measure/field_average.cpp
  src/measure/free_surface.cpp
  src/measure/coordination.cpp
  src/domain/decomposition.cpp
  src/domain/halo.cpp
  src/measure/components/measurements.cpp
  src/measure/components/bed.cpp
  src/measure/components/exit.cpp
  src/measure/components/fields.cpp
  src/measure/components/free_surface.cpp
  src/measure/components/escapes.cpp
  src/measure/components/averages.cpp
  src/measure/components/coordination.cpp
  src/run/driver.cpp
  src/run/driver_checkpoint.cpp
  src/xdmf.cpp
  src/h5_copy.cpp
)
target_include_directories(granflow_engine PUBLIC include)
target_link_libraries(granflow_engine
  PUBLIC Eigen3::Eigen spdlog::spdlog OpenMP::OpenMP_CXX
  PRIVATE granflow_warnings HDF5::HDF5)

# granflow_domain_mpi: one run split over MPI ranks, its messages
# (domain/exchange.hpp) and its step loop (domain/distributed.hpp); MPI stays
# out of granflow_engine.
if(GRANFLOW_HAVE_MPI)
  add_library(granflow_domain_mpi STATIC src/domain/exchange.cpp src/domain/distributed.cpp
                                        src/domain/mpi_ranks.cpp)
  target_link_libraries(granflow_domain_mpi PUBLIC granflow_engine MPI::MPI_CXX
                                            PRIVATE granflow_warnings)
endif()

# granflow_sha256: SHA-256 for the client and the server (OpenSSL), kept out of
# the engine library.
add_library(granflow_sha256 STATIC src/util/sha256.cpp)
target_include_directories(granflow_sha256 PUBLIC include)
target_link_libraries(granflow_sha256 PRIVATE OpenSSL::Crypto granflow_warnings)

# granflow_scenefile: the one converter from the protobuf schema to the engine scene.
add_subdirectory(scenefile)

add_executable(granflow-engine cli/main.cpp cli/report.cpp)
# granflow_sha256: the settled-bed cache's keys (the engine library itself needs none).
target_link_libraries(granflow-engine PRIVATE granflow_engine granflow_scenefile granflow_sha256
                                              granflow_warnings)

# granflow-engine-mpi: the same command line, its runs split over the ranks of
# mpiexec (run/ranks.hpp); only with MPI.
if(GRANFLOW_HAVE_MPI)
  add_executable(granflow-engine-mpi cli/main.cpp cli/report.cpp)
  target_compile_definitions(granflow-engine-mpi PRIVATE GRANFLOW_ENGINE_MPI)
  target_link_libraries(granflow-engine-mpi PRIVATE granflow_domain_mpi granflow_scenefile
                                                    granflow_sha256 granflow_warnings)
endif()

# granflow-stair: the rolling-and-bouncing stair model of the paper (sec. 3.1.1).
add_executable(granflow-stair cli/stair_main.cpp)
target_link_libraries(granflow-stair PRIVATE granflow_engine granflow_warnings)
