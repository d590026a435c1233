cmake_minimum_required(VERSION 3.25)
# C is enabled because find_package(HDF5 COMPONENTS C) needs it.
project(granflow VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# Warnings are errors in CI (CI=true) unless asked otherwise.
if(DEFINED ENV{CI} AND "$ENV{CI}" STREQUAL "true")
  set(_werror_default ON)
else()
  set(_werror_default OFF)
endif()
option(GRANFLOW_WERROR "Treat warnings as errors" ${_werror_default})
option(GRANFLOW_NATIVE "Tune for this machine's CPU (-march=native)" ON)
# The fuzz build (scripts/fuzz.sh): clang, every target instrumented for
# libFuzzer's coverage and with AddressSanitizer and UBSan; only the fuzz
# targets of tests/fuzz are meant to be built in it.
option(GRANFLOW_FUZZ "Build the libFuzzer targets (clang; ASan + UBSan)" OFF)
if(GRANFLOW_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "GRANFLOW_FUZZ needs clang (CC=clang CXX=clang++): libFuzzer is clang's")
  endif()
  add_compile_options(-fsanitize=address,undefined,fuzzer-no-link -fno-sanitize-recover=undefined
                      -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined)
endif()

add_library(granflow_warnings INTERFACE)
target_compile_options(granflow_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow
                                                   -Wnon-virtual-dtor -Wconversion-null)
if(GRANFLOW_WERROR)
  target_compile_options(granflow_warnings INTERFACE -Werror)
endif()
if(GRANFLOW_NATIVE)
  add_compile_options(-march=native)
endif()
# std::sqrt may then skip setting errno for a negative argument (nothing here
# reads errno), which is what lets the compiler vectorise a loop that takes
# square roots: the pair force loop's lanes (PairTerm::compute).
add_compile_options(-fno-math-errno)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(spdlog REQUIRED)
find_package(OpenMP REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(Protobuf REQUIRED)
# gRPC's config needs protobuf-compiler-grpc installed (scripts/setup.sh).
find_package(gRPC CONFIG REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(OpenSSL REQUIRED)
find_package(GTest REQUIRED)
find_package(benchmark QUIET)
# One run over MPI ranks (issue 36): ON, OFF, or AUTO (on when MPI's C++
# bindings are found: libopenmpi-dev, scripts/setup.sh). Without it the
# engine and everything else build and run as before; only the MPI parts
# (granflow_domain_mpi and its tests) are left out.
set(GRANFLOW_MPI AUTO CACHE STRING "Build the MPI parts: ON, OFF or AUTO")
set_property(CACHE GRANFLOW_MPI PROPERTY STRINGS ON OFF AUTO)
set(GRANFLOW_HAVE_MPI OFF)
if(NOT GRANFLOW_MPI STREQUAL "OFF")
  find_package(MPI COMPONENTS CXX)
  if(MPI_CXX_FOUND)
    set(GRANFLOW_HAVE_MPI ON)
  elseif(GRANFLOW_MPI STREQUAL "ON")
    message(FATAL_ERROR "GRANFLOW_MPI=ON but no MPI for C++ was found (apt-get install libopenmpi-dev)")
  endif()
endif()
message(STATUS "granflow: MPI parts ${GRANFLOW_HAVE_MPI}")

enable_testing()

add_subdirectory(proto)
add_subdirectory(client)
add_subdirectory(engine)
add_subdirectory(server)
add_subdirectory(tests)
add_subdirectory(bench)
if(GRANFLOW_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
