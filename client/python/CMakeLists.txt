# The Python package `granflow` (client/python/granflow): its sources and the
# stubs generated from proto/ (protoc --python_out, grpc_python_plugin) land
# together in <build>/python, which is the package's place for in-place use:
#   PYTHONPATH=<build>/python /usr/bin/python3 -c "import granflow"
# No generated file is kept in the source tree.
find_program(GRANFLOW_GRPC_PYTHON_PLUGIN grpc_python_plugin REQUIRED)
set(py_out ${CMAKE_BINARY_DIR}/python)
set(proto_dir ${CMAKE_SOURCE_DIR}/proto)
# (Not grpc/health/v1/health.proto: its Python module would be grpc.health.v1,
# inside the grpc package of python3-grpcio.)
set(protos granflow/v1/scene.proto granflow/v1/service.proto granflow/v1/engine_report.proto)
set(generated)
foreach(p ${protos})
  string(REGEX REPLACE "\\.proto$" "" stem ${p})
  list(APPEND generated ${py_out}/${stem}_pb2.py)
endforeach()
list(APPEND generated ${py_out}/granflow/v1/service_pb2_grpc.py)
set(proto_paths)
foreach(p ${protos})
  list(APPEND proto_paths ${proto_dir}/${p})
endforeach()
add_custom_command(
  OUTPUT ${generated}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${py_out}/granflow/v1
  COMMAND protobuf::protoc -I ${proto_dir} --python_out=${py_out} --grpc_python_out=${py_out}
          --plugin=protoc-gen-grpc_python=${GRANFLOW_GRPC_PYTHON_PLUGIN} ${protos}
  DEPENDS ${proto_paths}
  WORKING_DIRECTORY ${proto_dir}
  COMMENT "Python stubs of proto/ into ${py_out}")

# The sources and the browser view's page (granflow/view_static).
file(GLOB granflow_python_sources CONFIGURE_DEPENDS RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}
     ${CMAKE_CURRENT_SOURCE_DIR}/granflow/*.py ${CMAKE_CURRENT_SOURCE_DIR}/granflow/view_static/*)
set(copied)
foreach(name ${granflow_python_sources})
  add_custom_command(OUTPUT ${py_out}/${name}
                     COMMAND ${CMAKE_COMMAND} -E copy_if_different ${CMAKE_CURRENT_SOURCE_DIR}/${name}
                             ${py_out}/${name}
                     DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${name})
  list(APPEND copied ${py_out}/${name})
endforeach()
# granflow-view: the browser view, started from the build tree.
file(GENERATE OUTPUT ${py_out}/granflow-view CONTENT
"#!/bin/sh\n# The browser view of a granflow server (granflow/view.py).\nPYTHONPATH=\"${py_out}\${PYTHONPATH:+:\$PYTHONPATH}\" exec /usr/bin/python3 -m granflow.view \"\$@\"\n"
     FILE_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ WORLD_EXECUTE)
add_custom_target(granflow_python ALL DEPENDS ${generated} ${copied})
