# End-to-end tests of granflow-server and the granflow client on loopback
# (server_test.py: each scenario starts its own server on a free port).
set(granflow_server_scenarios submit_watch_fetch big_snapshot watchers cancel errors kill_restart
                              engine_crash run_gone_bad sigterm_resume suggest_dt study identity journal_full stalled_engine
                              delete_and_retention damaged_journal hostile storage_quota
                              thousand_watchers partial_summary parameter_study health_port
                              disk_full_queued read_only_jobs_dir cheap_calls bed_cache)
# A job over MPI ranks, where granflow-engine-mpi is built.
if(GRANFLOW_HAVE_MPI)
  list(APPEND granflow_server_scenarios ranks)
endif()

# A full disk on demand (fault_inject.c, LD_PRELOAD), for journal_full.
add_library(granflow_fault_inject SHARED fault_inject.c)
target_link_libraries(granflow_fault_inject PRIVATE ${CMAKE_DL_LIBS})
set_target_properties(granflow_fault_inject PROPERTIES PREFIX "" OUTPUT_NAME fault_inject)

# issue 19's hostile requests, with the raw stub (server_test.py hostile).
add_executable(hostile_client hostile_client.cpp)
target_link_libraries(hostile_client PRIVATE granflow_grpc granflow_warnings)

# Many watchers from one process (server_test.py thousand_watchers, bench/watchers.py).
add_executable(watch_swarm watch_swarm.cpp)
target_link_libraries(watch_swarm PRIVATE granflow_grpc granflow_warnings)

foreach(s ${granflow_server_scenarios})
  add_test(NAME server_${s}
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/server_test.py ${s}
                   --server $<TARGET_FILE:granflow-server> --client $<TARGET_FILE:granflow>
                   --fault-inject $<TARGET_FILE:granflow_fault_inject>
                   --hostile-client $<TARGET_FILE:hostile_client>
                   --watch-swarm $<TARGET_FILE:watch_swarm>
                   --workdir ${CMAKE_CURRENT_BINARY_DIR}/work)
  set_tests_properties(server_${s} PROPERTIES TIMEOUT 600 ENVIRONMENT "OMP_NUM_THREADS=1")
endforeach()
