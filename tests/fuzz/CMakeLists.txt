# libFuzzer targets (GRANFLOW_FUZZ=ON, clang): scripts/fuzz.sh builds and runs them.
add_executable(fuzz_resolve fuzz_resolve.cpp)
target_link_libraries(fuzz_resolve PRIVATE granflow_server_lib granflow_warnings)
target_link_options(fuzz_resolve PRIVATE -fsanitize=fuzzer)
