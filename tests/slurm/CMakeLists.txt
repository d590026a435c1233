# granflow-server's Slurm executor against a real single-node Slurm started by
# each scenario (slurm_test.py, slurm_cluster.py; label "slurm": ctest -L slurm).
set(granflow_slurm_scenarios submit_fetch cancel requeue time_limit server_kill engine_crash node_down
                              sbatch_fails controller_down damaged_reports)
if(GRANFLOW_HAVE_MPI)
  list(APPEND granflow_slurm_scenarios ranks)
endif()

foreach(s ${granflow_slurm_scenarios})
  add_test(NAME slurm_${s}
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/slurm_test.py ${s}
                   --server $<TARGET_FILE:granflow-server> --client $<TARGET_FILE:granflow>
                   --workdir ${CMAKE_CURRENT_BINARY_DIR}/work)
  set_tests_properties(slurm_${s} PROPERTIES TIMEOUT 900 LABELS slurm ENVIRONMENT "OMP_NUM_THREADS=1")
endforeach()
