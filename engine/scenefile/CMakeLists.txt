# granflow_scenefile: the one converter from the protobuf scene schema
# (granflow_proto) to the engine's plain granflow::Scene, and JSON scene files.
add_library(granflow_scenefile src/scenefile.cpp src/setting.cpp)
target_include_directories(granflow_scenefile PUBLIC include)
target_link_libraries(granflow_scenefile
  PUBLIC granflow_engine granflow_proto protobuf::libprotobuf
  PRIVATE granflow_warnings)
