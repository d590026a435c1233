# The thin client `granflow`: gRPC stubs and the command line, no engine. The
# scene JSON is parsed straight into granflow.v1.Scene; the server validates it.
#
# granflow_client_args: the command line -> request messages (pure, tested by
#   tests/test_client_args.cpp).
# granflow_client_streams: what watch and fetch make of their streams: event
#   lines, progress, snapshots reassembled and written, the verified download,
#   exit codes (tests/test_client_streams.cpp).
add_library(granflow_client_args STATIC args.cpp help.cpp values.cpp)
target_include_directories(granflow_client_args PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(granflow_client_args PUBLIC granflow_proto protobuf::libprotobuf
                                           PRIVATE granflow_warnings)

add_library(granflow_client_streams STATIC watch.cpp fetch.cpp status.cpp study.cpp)
target_include_directories(granflow_client_streams PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
# gRPC only for its StatusCode enum (status.hpp).
target_link_libraries(granflow_client_streams PUBLIC granflow_proto gRPC::grpc++ granflow_sha256
                                              PRIVATE granflow_warnings)

add_executable(granflow main.cpp connection.cpp watch_command.cpp study_commands.cpp)
target_link_libraries(granflow PRIVATE granflow_client_args granflow_client_streams granflow_grpc
                                       granflow_warnings)

# The Python package (client/python): stubs and sources into <build>/python.
add_subdirectory(python)
