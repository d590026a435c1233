# granflow-server: the gRPC job server. The library holds everything but
# main() so the server's parts can be tested on their own; the server knows
# no physics (scenes are resolved by granflow_scenefile, runs are granflow-engine
# child processes).
add_library(granflow_server_lib STATIC
  auth.cpp config.cpp errors.cpp event_log.cpp executor.cpp job_manager.cpp job_results.cpp
  job_runs.cpp job_storage.cpp job_watch.cpp journal.cpp local_executor.cpp report_reader.cpp
  resolve.cpp service.cpp slurm_executor.cpp text.cpp)
target_include_directories(granflow_server_lib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(granflow_server_lib
  PUBLIC granflow_grpc granflow_scenefile granflow_sha256 spdlog::spdlog SQLite::SQLite3
  PRIVATE granflow_warnings)

add_executable(granflow-server main.cpp)
target_link_libraries(granflow-server PRIVATE granflow_server_lib gRPC::grpc++_reflection
                                              granflow_warnings)
# The engine is the server's child: build it with the server.
add_dependencies(granflow-server granflow-engine)
