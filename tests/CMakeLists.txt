# One executable per tests/test_*.cpp, each registered with CTest through
# gtest_discover_tests so that ctest lists every case.
include(GoogleTest)
file(GLOB granflow_test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
foreach(src ${granflow_test_sources})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(${name} PRIVATE granflow_engine granflow_scenefile granflow_warnings
                                        HDF5::HDF5 GTest::gtest GTest::gtest_main)
  if(name MATCHES "^test_server_")
    target_link_libraries(${name} PRIVATE granflow_server_lib)
  endif()
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60
                       PROPERTIES ENVIRONMENT "GRANFLOW_SOURCE_DIR=${PROJECT_SOURCE_DIR}")
endforeach()
# test_health checks the stability map's probe (bench/stability_probe.hpp).
target_include_directories(test_health PRIVATE ${PROJECT_SOURCE_DIR}/bench)
# test_accuracy asserts the orders of bench/collision_probe.hpp's single collision.
target_include_directories(test_accuracy PRIVATE ${PROJECT_SOURCE_DIR}/bench)
# The client's tests link its libraries too (client/CMakeLists.txt).
target_link_libraries(test_client_args PRIVATE granflow_client_args)
target_link_libraries(test_client_streams PRIVATE granflow_client_streams)
target_link_libraries(test_client_study PRIVATE granflow_client_args granflow_client_streams)

# test_engine_cli and test_engine_cli_errors run the engine binary as the server
# does (a child process with a report pipe, killed and resumed).
foreach(t test_engine_cli test_engine_cli_errors)
  target_compile_definitions(${t} PRIVATE GRANFLOW_ENGINE_EXE="$<TARGET_FILE:granflow-engine>")
  add_dependencies(${t} granflow-engine)
endforeach()

# ---- output files opened by their consumers: ParaView and the figure script ----
# make_sample_output writes small output files through the real writer, XDMF
# and measurement code (a prescribed flow, no DEM), the fixture the checks use.
add_executable(make_sample_output make_sample_output.cpp)
target_link_libraries(make_sample_output PRIVATE granflow_engine granflow_warnings)
set(granflow_sample_dir ${CMAKE_CURRENT_BINARY_DIR}/sample_output)
add_test(NAME sample_output_setup
         COMMAND ${CMAKE_COMMAND} -E make_directory ${granflow_sample_dir})
add_test(NAME sample_output COMMAND make_sample_output ${granflow_sample_dir}/sample.h5)
add_test(NAME sample_output_second
         COMMAND make_sample_output ${granflow_sample_dir}/sample_fast.h5 0.25 0.6)
set_tests_properties(sample_output_setup PROPERTIES FIXTURES_SETUP sample_dir)
set_tests_properties(sample_output sample_output_second PROPERTIES
                     FIXTURES_REQUIRED sample_dir FIXTURES_SETUP sample_output)

# pvpython: Debian's paraview + python3-paraview (scripts/setup.sh). It runs
# headless here with no display; QT_QPA_PLATFORM=offscreen keeps a stray
# DISPLAY from mattering. Without pvpython the tests are skipped (exit 77),
# loudly, not left out.
find_program(GRANFLOW_PVPYTHON pvpython)
set(granflow_pv_check ${CMAKE_CURRENT_SOURCE_DIR}/paraview_check.py)
set(granflow_pv_tests paraview_opens_sample paraview_rejects_wrong_frame_count
                      paraview_rejects_broken_sidecar)
if(GRANFLOW_PVPYTHON)
  add_test(NAME paraview_opens_sample
           COMMAND ${GRANFLOW_PVPYTHON} ${granflow_pv_check} ${granflow_sample_dir}/sample.xdmf
                   --frames 13 --grains 240 --bins 96
                   --average ${granflow_sample_dir}/sample.average.xdmf --windows 3)
  # The check fails when the file is not what it expects: a wrong frame count,
  # and a sidecar whose positions are another dataset. (If making the broken
  # copy fails, the test exits 0, which WILL_FAIL counts as a failure.)
  add_test(NAME paraview_rejects_wrong_frame_count
           COMMAND ${GRANFLOW_PVPYTHON} ${granflow_pv_check} ${granflow_sample_dir}/sample.xdmf
                   --frames 12 --grains 240 --bins 96)
  add_test(NAME paraview_rejects_broken_sidecar
           COMMAND sh -c "sed 's|/particles/all/position/value|/particles/all/velocity/value|' \
\"$1/sample.xdmf\" > \"$1/broken.xdmf\" || exit 0; exec \"$2\" \"$3\" \"$1/broken.xdmf\" \
--h5 \"$1/sample.h5\" --frames 13 --grains 240 --bins 96"
                   -- ${granflow_sample_dir} ${GRANFLOW_PVPYTHON} ${granflow_pv_check})
  set_tests_properties(paraview_rejects_wrong_frame_count paraview_rejects_broken_sidecar
                       PROPERTIES WILL_FAIL TRUE)
else()
  foreach(t ${granflow_pv_tests})
    add_test(NAME ${t} COMMAND sh -c
             "echo 'pvpython not found: apt-get install paraview python3-paraview' >&2; exit 77")
  endforeach()
endif()
set_tests_properties(${granflow_pv_tests} PROPERTIES
                     FIXTURES_REQUIRED sample_output ENVIRONMENT "QT_QPA_PLATFORM=offscreen"
                     SKIP_RETURN_CODE 77 TIMEOUT 120)

# granflow-engine summary (the result without its particle frames, what a
# study fetches) of the sample: every other object, attribute and value as in
# the sample, the same bytes each time.
add_test(NAME summary_of_sample
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/summary_check.py
                 $<TARGET_FILE:granflow-engine> ${granflow_sample_dir}/sample.h5
                 ${granflow_sample_dir}/summary)
set_tests_properties(summary_of_sample PROPERTIES FIXTURES_REQUIRED sample_output TIMEOUT 60)

# scripts/figures.py on the two sample files: every panel drawn into PNGs.
add_test(NAME figures_from_sample
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/figures_check.py
                 ${PROJECT_SOURCE_DIR}/scripts/figures.py ${granflow_sample_dir}/figures
                 ${granflow_sample_dir}/sample.h5 ${granflow_sample_dir}/sample_fast.h5
                 --stair $<TARGET_FILE:granflow-stair>)
set_tests_properties(figures_from_sample PROPERTIES FIXTURES_REQUIRED sample_output
                     ENVIRONMENT "MPLBACKEND=Agg" TIMEOUT 120)

# The study report's measurements on the committed study: the exit region from
# the count fields equals the engine's exit_difference frame by frame, the
# stream leaving the slot and its last window, the fit's 95% coverage.
add_test(NAME study_report_measures
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/study_report_check.py
                 ${PROJECT_SOURCE_DIR}/results/paper-B5)
set_tests_properties(study_report_measures PROPERTIES ENVIRONMENT "MPLBACKEND=Agg" TIMEOUT 120)

# A parameter study's report: the ranking against targets on made-up numbers
# of known answer, the varied fields, and granflow.load's until.
add_test(NAME study_report_calibration
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/calibration_check.py
                 ${PROJECT_SOURCE_DIR}/results/paper-B5)
set_tests_properties(study_report_calibration PROPERTIES ENVIRONMENT "MPLBACKEND=Agg" TIMEOUT 120)

# scripts/escape_profile.py (the surface layer's outward speeds by distance from
# the feed stream) on a made-up result file of known answer.
add_test(NAME escape_profile
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/escape_profile_check.py
                 ${PROJECT_SOURCE_DIR}/scripts/escape_profile.py
                 ${CMAKE_CURRENT_BINARY_DIR}/escape_profile)
set_tests_properties(escape_profile PROPERTIES TIMEOUT 60)

# The committed report regenerates from the committed summaries alone (the
# issue's "scripts/study.py results/paper-B5 on a fresh clone").
add_test(NAME study_report_regenerates
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/study_regenerates.py
                 ${PROJECT_SOURCE_DIR}/results/paper-B5)
set_tests_properties(study_report_regenerates PROPERTIES TIMEOUT 300)
add_test(NAME study_report_regenerates_B20
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/study_regenerates.py
                 ${PROJECT_SOURCE_DIR}/results/paper-B20 --reference ${PROJECT_SOURCE_DIR}/results/paper-B5)
set_tests_properties(study_report_regenerates_B20 PROPERTIES TIMEOUT 300)
add_test(NAME study_report_regenerates_calibrated
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/study_regenerates.py
                 ${PROJECT_SOURCE_DIR}/results/calibrated-B5)
set_tests_properties(study_report_regenerates_calibrated PROPERTIES TIMEOUT 300)

# A partial run at another depth through the report: before its first window
# closes (the depth table from frames alone) and after (the paper's table too).
add_test(NAME study_report_depth
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/study_depth_check.py
                 $<TARGET_FILE:granflow-engine> ${CMAKE_CURRENT_BINARY_DIR}/study_depth)
set_tests_properties(study_report_depth PROPERTIES TIMEOUT 300 ENVIRONMENT "OMP_NUM_THREADS=1")

# granflow-engine run end to end on a channel scene small enough to settle at
# once (60 grains, the settling criterion met at the first check): the fields,
# windows, exit observables and fit in the file, opened by ParaView and h5py.
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/quick_channel.json [=[
{"name": "quick-channel", "gravity": {"y": -1},
 "species": [{"name": "large", "diameter": 1}, {"name": "small", "diameter": 0.5}],
 "contacts": {"default_law": {"linear": {"k_n": 2000, "gamma_n": 20, "mu": 0.5}}},
 "run": {"time_step": 0.001, "duration": 1.0, "output_interval": 0.1},
 "channel": {"width": 8, "height": 12, "depth": 3, "slot_width": 2,
   "counts": [{"species": "large", "count": "30"}, {"species": "small", "count": "30"}],
   "seed": "3", "settle_kinetic_energy": 1e6, "settle_check_interval": 0.01},
 "measure": {"fields": {"bin_size": 2}, "averages": {"window": 0.45},
   "exit": {"x0": 2, "x1": 6, "y0": 0, "y1": 3}, "free_surface": {}, "escapes": {}, "bed": {}}}
]=])
add_test(NAME cli_channel_measurements
         COMMAND granflow-engine run ${CMAKE_CURRENT_BINARY_DIR}/quick_channel.json
                 -o ${granflow_sample_dir}/cli.h5 --threads 1)
set_tests_properties(cli_channel_measurements PROPERTIES FIXTURES_REQUIRED sample_dir
                     FIXTURES_SETUP cli_output TIMEOUT 60)
# 11 frames at t = 0, 0.1, ..., 1; windows of 0.45 end at the samples 0.5 and
# 0.9 (6 and 4 samples), the partial last one holds t = 1; 4 x 6 bins.
add_test(NAME cli_channel_layout
         COMMAND /usr/bin/python3 -c [=[
import sys, h5py, numpy as np
f = h5py.File(sys.argv[1], "r")
assert f["fields/ux/value"].shape == (11, 6, 4), f["fields/ux/value"].shape
a = f["fields_average/ux"]
assert list(a["samples"][()]) == [6, 4, 1], list(a["samples"][()])
assert np.isclose(a["t_last"][-1], 1.0) and np.isclose(a["t_first"][1], 0.6), a["t_last"][()]
assert list(f["fields"].attrs["x_edges"]) == [0, 2, 4, 6, 8]
for name in ("exit_n_large", "exit_n_small", "exit_difference"):
    assert f[f"observables/{name}/value"].shape == (11,), name
n_l, n_s = (f[f"observables/exit_n_{k}/value"][()] for k in ("large", "small"))
d = f["observables/exit_difference/value"][()]
ok = n_l + n_s > 0
assert np.allclose(d[ok], ((n_l - n_s) / (n_l + n_s))[ok]) and np.all(np.isnan(d[~ok]))
e = dict(f["observables/exit_difference"].attrs)
for key in ("fit_model", "fit_samples", "fit_converged"):
    assert key in e, key
assert e["fit_converged"] == 0 or all(k in e for k in ("fit_a", "fit_b_lo", "fit_rss"))
print("cli_channel_layout: fields, windows, exit observables and fit attributes as documented")
]=] ${granflow_sample_dir}/cli.h5)
add_test(NAME cli_channel_h5md_layout
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/h5md_check.py
                 ${granflow_sample_dir}/cli.h5)
# The quick channel is too narrow for a fitted surface (no column outside the
# stream and the wall margins): theta is NaN, and must still be what the
# solids fraction gives; the escape group is there with consistent rows.
add_test(NAME cli_channel_free_surface_layout
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/escapes_check.py
                 ${PROJECT_SOURCE_DIR}/scripts/figures.py ${granflow_sample_dir}/cli.h5)
set_tests_properties(cli_channel_layout cli_channel_h5md_layout cli_channel_free_surface_layout
                     PROPERTIES FIXTURES_REQUIRED cli_output)

# A channel wide enough for a free surface on each side of the feed stream
# (20 d_p, slot 4: three fitted columns of 2 d_p per side) with a bed of
# 1400 soft grains settled loosely, flowing for 30 time units (about 10 s on
# one core): theta per frame and window, and a few hundred escapes.
# (Written and run by granflow_escape_channel below, with no insert.)
set(granflow_escape_channel_json [=[
{"name": "@scene_name@", "gravity": {"y": -1},
 "species": [{"name": "large", "diameter": 1}, {"name": "small", "diameter": 0.5}],
 "contacts": {"default_law": {"linear": {"k_n": 2000, "gamma_n": 20, "mu": 0.5}}},
 "run": {"time_step": 0.001, "duration": 30.0, "output_interval": 1},
 "channel": {"width": 20, "height": 24, "depth": 3, "slot_width": 4, @scene_inserts@
   "counts": [{"species": "large", "count": "700"}, {"species": "small", "count": "700"}],
   "seed": "3", "settle_kinetic_energy": 1e-2, "settle_check_interval": 0.5},
 "measure": {"fields": {}, "averages": {"window": 5}, "exit": {}, "free_surface": {},
   "escapes": {}, "bed": {}}}
]=])
# Writes that channel as <stem>.json named SCENE_NAME with SCENE_INSERTS
# (JSON members of the channel object, each ending in a comma) added, and
# the test TEST that runs it to ${granflow_sample_dir}/OUTPUT, setting up
# the fixture FIXTURE.
function(granflow_escape_channel test stem scene_name scene_inserts output fixture)
  string(CONFIGURE "${granflow_escape_channel_json}" json @ONLY)
  file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/${stem}.json "${json}")
  add_test(NAME ${test}
           COMMAND granflow-engine run ${CMAKE_CURRENT_BINARY_DIR}/${stem}.json
                   -o ${granflow_sample_dir}/${output} --threads 1)
  set_tests_properties(${test} PROPERTIES FIXTURES_REQUIRED sample_dir
                       FIXTURES_SETUP ${fixture} TIMEOUT 120)
endfunction()
granflow_escape_channel(cli_channel_escapes escape_channel escape-channel ""
                        cli_escapes.h5 cli_escapes_output)
# The surface recomputed from the fields, the escape rows against their
# definition and the frames, figures.py's reading of them; then copies with one
# thing wrong each must be rejected.
add_test(NAME cli_channel_escapes_check
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/escapes_check.py
                 ${PROJECT_SOURCE_DIR}/scripts/figures.py ${granflow_sample_dir}/cli_escapes.h5
                 --min-escapes 50 --finite-theta 0.5
                 --mutants ${granflow_sample_dir}/escape_mutants)
add_test(NAME figures_from_cli_escapes
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/figures_check.py
                 ${PROJECT_SOURCE_DIR}/scripts/figures.py ${granflow_sample_dir}/figures_escapes
                 ${granflow_sample_dir}/cli_escapes.h5 --escapes)
set_tests_properties(cli_channel_escapes_check figures_from_cli_escapes PROPERTIES
                     FIXTURES_REQUIRED cli_escapes_output ENVIRONMENT "MPLBACKEND=Agg"
                     TIMEOUT 120)
# The same channel with two inserts buried in the bed under the fitted
# columns (x = 4.5 and 15.5, D = 4, axes at y = 5, the bed ~11 high): the
# free surface counts their room as bed, as recomputed from the fields (a
# scan reading the fraction alone would end at the inserts).
granflow_escape_channel(cli_channel_inserts_escapes escape_channel_inserts escape-channel-inserts
  [=["inserts": [{"x": 4.5, "height": 5, "diameter": 4}, {"x": 15.5, "height": 5, "diameter": 4}],]=]
  cli_escapes_inserts.h5 cli_escapes_inserts_output)
add_test(NAME cli_channel_inserts_free_surface_check
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/escapes_check.py
                 ${PROJECT_SOURCE_DIR}/scripts/figures.py
                 ${granflow_sample_dir}/cli_escapes_inserts.h5 --finite-theta 0.5)
set_tests_properties(cli_channel_inserts_free_surface_check PROPERTIES
                     FIXTURES_REQUIRED cli_escapes_inserts_output ENVIRONMENT "MPLBACKEND=Agg"
                     TIMEOUT 120)
if(GRANFLOW_PVPYTHON)
  add_test(NAME paraview_opens_cli_output
           COMMAND ${GRANFLOW_PVPYTHON} ${granflow_pv_check} ${granflow_sample_dir}/cli.xdmf
                   --frames 11 --grains 60 --bins 24
                   --average ${granflow_sample_dir}/cli.average.xdmf --windows 3)
  set_tests_properties(paraview_opens_cli_output PROPERTIES FIXTURES_REQUIRED cli_output
                       ENVIRONMENT "QT_QPA_PLATFORM=offscreen" TIMEOUT 120)
endif()
add_subdirectory(server)
add_subdirectory(python)
add_subdirectory(slurm)

# deploy/: the manifests (Kubernetes and compose, their probes on the
# health-only port) against the schemas, and the broken ones refused; and the
# container image end to end (deploy/test-image.sh: built from this tree's
# sources, TLS and tokens, the image's HEALTHCHECK on the plaintext health
# port, a job, SIGTERM and resume on the volume, compose). Both need root and
# scripts/setup.sh's deploy group (podman, buildah, debootstrap; kubectl,
# node): without them they fail saying what is missing, they never skip.
add_test(NAME deploy_manifests COMMAND bash ${PROJECT_SOURCE_DIR}/deploy/validate-manifests.sh)
add_test(NAME deploy_manifests_self_test
         COMMAND bash ${PROJECT_SOURCE_DIR}/deploy/validate-manifests.sh --self-test)
set_tests_properties(deploy_manifests deploy_manifests_self_test PROPERTIES TIMEOUT 600
                     RESOURCE_LOCK deploy_npm)
add_test(NAME deploy_image COMMAND bash ${PROJECT_SOURCE_DIR}/deploy/test-image.sh --rebuild)
set_tests_properties(deploy_image PROPERTIES TIMEOUT 3600
                     ENVIRONMENT "GRANFLOW_CLIENT=$<TARGET_FILE:granflow>")

# The column limit of .clang-format on every C and C++ source, and the check
# itself shown to fail on a line one column over.
add_test(NAME line_length COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/line_length_check.py
                                  ${PROJECT_SOURCE_DIR})
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/line_length_over.cpp
     "// ${PROJECT_NAME}: one line of 101 columns follows\nint x = 0;  //")
string(REPEAT "." 87 granflow_dots)
file(APPEND ${CMAKE_CURRENT_BINARY_DIR}/line_length_over.cpp "${granflow_dots}\n")
add_test(NAME line_length_self_test
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/line_length_check.py
                 ${PROJECT_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR}/line_length_over.cpp)
set_tests_properties(line_length_self_test PROPERTIES PASS_REGULAR_EXPRESSION
                     "line_length_over.cpp:2: 101 columns")

# ---- one run over MPI ranks (issue 36) ----
# The messages between ranks (domain/exchange.hpp) at 1, 2 and 3 ranks, under
# mpiexec, oversubscribed on a 2-core machine; as root Open MPI needs its two
# consent variables, and in a container the shared-memory transport its
# single-copy mechanism off. Built where MPI is (GRANFLOW_MPI; the test
# command asks for it, so that a machine without MPI fails rather than skips).
# And one simulation over the ranks (domain/distributed.hpp) against one process.
if(GRANFLOW_HAVE_MPI)
  foreach(t exchange distributed)
    add_executable(mpi_test_${t} mpi/test_${t}.cpp mpi/gtest_mpi_main.cpp)
    target_include_directories(mpi_test_${t} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
    target_link_libraries(mpi_test_${t} PRIVATE granflow_domain_mpi granflow_warnings
                                                GTest::gtest)
    foreach(ranks 1 2 3)
      add_test(NAME mpi_${t}_${ranks}
               COMMAND ${MPIEXEC_EXECUTABLE} ${MPIEXEC_NUMPROC_FLAG} ${ranks} --oversubscribe
                       --bind-to none $<TARGET_FILE:mpi_test_${t}>)
      set_tests_properties(mpi_${t}_${ranks} PROPERTIES TIMEOUT 300 ENVIRONMENT
        "OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1;OMPI_MCA_btl_vader_single_copy_mechanism=none;OMP_NUM_THREADS=1")
    endforeach()
  endforeach()
  # The channel's whole protocol over 1, 2 and 3 ranks (granflow-engine-mpi)
  # against one process's seeds, and a 2-rank checkpoint resumed on 3 ranks
  # and in one process.
  add_test(NAME mpi_channel_ranks
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/mpi/channel_ranks.py
                   $<TARGET_FILE:granflow-engine> $<TARGET_FILE:granflow-engine-mpi>
                   ${MPIEXEC_EXECUTABLE} ${CMAKE_CURRENT_BINARY_DIR}/mpi_channel_ranks)
  set_tests_properties(mpi_channel_ranks PROPERTIES TIMEOUT 900 ENVIRONMENT
    "OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1;OMPI_MCA_btl_vader_single_copy_mechanism=none;OMP_NUM_THREADS=1;OMPI_MCA_mpi_yield_when_idle=1")
endif()
