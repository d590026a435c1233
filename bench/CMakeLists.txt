# Benchmarks print figures; they are never part of the test suite.
add_executable(bench_packing bench_packing.cpp)
target_link_libraries(bench_packing PRIVATE granflow_engine granflow_warnings)

add_executable(bench_channel bench_channel.cpp)
target_link_libraries(bench_channel PRIVATE granflow_engine granflow_scenefile granflow_warnings)

# The granflow side of the peer benchmark (bench/peer/run.py): the channel's
# state for LAMMPS and LIGGGHTS, and granflow's timed run from it.
add_executable(bench_peer_state bench_peer_state.cpp)
target_link_libraries(bench_peer_state PRIVATE granflow_engine granflow_scenefile granflow_warnings)

# The stability map: the largest stable dt / t_c0 against damping, measured
# (stability_probe.hpp, shared with tests/test_stability.cpp) beside the theory.
add_executable(bench_stability_map bench_stability_map.cpp)
target_link_libraries(bench_stability_map PRIVATE granflow_engine granflow_warnings)

# Error against run time (issue 7): the reduced channel's ladder of settings
# and the single collision's orders (collision_probe.hpp, shared with
# tests/test_accuracy.cpp); docs/accuracy.md.
add_executable(bench_accuracy bench_accuracy.cpp)
target_link_libraries(bench_accuracy PRIVATE granflow_engine granflow_scenefile granflow_warnings)

# The output's cost per frame from 10 to 10,000 frames (the XDMF sidecar's
# schedule, issue 21).
add_executable(bench_output bench_output.cpp)
target_link_libraries(bench_output PRIVATE granflow_engine granflow_warnings)
# This core's ceilings for the pair loop's roofline (docs/engine.md, "The roofline").
add_executable(roofline_peak roofline_peak.cpp)
target_link_libraries(roofline_peak PRIVATE granflow_warnings)

add_executable(bench_decomposition bench_decomposition.cpp)
target_link_libraries(bench_decomposition PRIVATE granflow_engine granflow_warnings)

# The peer benchmark's channel over MPI ranks (domain/distributed.hpp) against
# one process: mpiexec -n R bench_ranks --data out/peer/B5/no-insert.data.
if(GRANFLOW_HAVE_MPI)
  add_executable(bench_ranks bench_ranks.cpp)
  target_link_libraries(bench_ranks PRIVATE granflow_domain_mpi granflow_scenefile
                                            granflow_warnings)
  # One message and one reduction between two ranks (bench/scaling.py's model).
  add_executable(bench_pingpong bench_pingpong.cpp)
  target_link_libraries(bench_pingpong PRIVATE MPI::MPI_CXX granflow_warnings)
endif()
