# granflow_proto: the C++ messages generated from proto/granflow/v1/*.proto
# (scene, service, engine_report) and grpc/health/v1/health.proto; granflow_grpc: the gRPC service stubs of
# service.proto and health.proto on top of them. Generated headers land in the build tree as
# "granflow/v1/<name>.pb.h" and "granflow/v1/<name>.grpc.pb.h".
file(GLOB granflow_proto_files CONFIGURE_DEPENDS
     ${CMAKE_CURRENT_SOURCE_DIR}/granflow/v1/*.proto)
# The standard health protocol, for clients (the server's health service is gRPC's own).
list(APPEND granflow_proto_files ${CMAKE_CURRENT_SOURCE_DIR}/grpc/health/v1/health.proto)

add_library(granflow_proto STATIC ${granflow_proto_files})
protobuf_generate(TARGET granflow_proto LANGUAGE cpp
                  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
                  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
# SYSTEM: generated code is not ours to keep warning-free under -Wshadow and friends.
target_include_directories(granflow_proto SYSTEM PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(granflow_proto PUBLIC protobuf::libprotobuf)
set_target_properties(granflow_proto PROPERTIES POSITION_INDEPENDENT_CODE ON)

add_library(granflow_grpc STATIC ${CMAKE_CURRENT_SOURCE_DIR}/granflow/v1/service.proto
                                 ${CMAKE_CURRENT_SOURCE_DIR}/grpc/health/v1/health.proto)
protobuf_generate(TARGET granflow_grpc LANGUAGE grpc
                  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
                  PLUGIN protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>
                  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
                  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(granflow_grpc PUBLIC granflow_proto gRPC::grpc++)
set_target_properties(granflow_grpc PROPERTIES POSITION_INDEPENDENT_CODE ON)
