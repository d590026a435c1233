# granflow_proto: the C++ code generated from the one schema, proto/granflow/v1/*.proto.
# Generated headers land in the build tree as "granflow/v1/<name>.pb.h".
#
# gRPC services come later: add the service .proto files to the glob, and run
# protobuf_generate a second time on the same target with
#   LANGUAGE grpc GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
#   PLUGIN protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>
# then link gRPC::grpc++ PUBLIC.
file(GLOB granflow_proto_files CONFIGURE_DEPENDS
     ${CMAKE_CURRENT_SOURCE_DIR}/granflow/v1/*.proto)

add_library(granflow_proto STATIC ${granflow_proto_files})
protobuf_generate(TARGET granflow_proto LANGUAGE cpp
                  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
                  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
# SYSTEM: generated code is not ours to keep warning-free under -Wshadow and friends.
target_include_directories(granflow_proto SYSTEM PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(granflow_proto PUBLIC protobuf::libprotobuf)
set_target_properties(granflow_proto PROPERTIES POSITION_INDEPENDENT_CODE ON)
