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
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60
                       PROPERTIES ENVIRONMENT "GRANFLOW_SOURCE_DIR=${PROJECT_SOURCE_DIR}")
endforeach()
