# The device: the Cube-3 pipeline and the mesh renderer as one static library.
# Sources are found by folder (src/<unit>/*.cpp); files ending in _test.cpp are
# GoogleTest units, and files ending in _sse42.cpp / _avx2.cpp are compiled for that
# instruction set only and reached through runtime dispatch (the fast engine's SIMD kernels
# instead are compiled for every instruction set from one source by Google Highway).
cmake_minimum_required(VERSION 3.20)
if(CMAKE_SOURCE_DIR STREQUAL CMAKE_CURRENT_SOURCE_DIR)
  project(cube3core LANGUAGES CXX)  # built on its own for ctest
endif()
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")

find_package(Threads REQUIRED)
# Google Highway (Debian's libhwy-dev): the fast engine's SIMD kernels, one source for every
# instruction set with runtime dispatch (src/fast/raycast_simd.cpp).
find_package(hwy REQUIRED)
# libdeflate (Debian's libdeflate-dev): the PNG encoder of lossless frames (src/encode).
find_path(LIBDEFLATE_INCLUDE_DIR libdeflate.h REQUIRED)
find_library(LIBDEFLATE_LIBRARY NAMES deflate REQUIRED)

set(CUBE3_WARNINGS -Wall -Wextra -Wpedantic -Wno-unused-parameter)
if(NOT CMAKE_SOURCE_DIR STREQUAL CMAKE_CURRENT_SOURCE_DIR)
  set(CUBE3_WARNINGS ${CUBE3_WARNINGS} PARENT_SCOPE)  # for the pybind11 module in the root build
endif()

option(CUBE3_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
if(CUBE3_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

file(GLOB_RECURSE CUBE3_ALL_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
set(CUBE3_SOURCES "")
set(CUBE3_TESTS "")
foreach(f ${CUBE3_ALL_SOURCES})
  if(f MATCHES "_test\\.cpp$")
    list(APPEND CUBE3_TESTS ${f})
  else()
    list(APPEND CUBE3_SOURCES ${f})
  endif()
  if(f MATCHES "_sse42\\.cpp$")
    set_source_files_properties(${f} PROPERTIES COMPILE_OPTIONS "-msse4.2")
  elseif(f MATCHES "_avx2\\.cpp$")
    set_source_files_properties(${f} PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma;-mf16c")
  endif()
endforeach()

if(CUBE3_SANITIZE)
  # Under the sanitizers the SIMD march (every mode x shading x whole/brick frame, per target) is
  # one translation unit that took 17 minutes to compile for AVX2 + AVX-512; the sanitized build
  # keeps the AVX2 target (and NEON on Arm). The Release build (make cpp-test) tests every target.
  set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/src/fast/raycast_simd.cpp PROPERTIES COMPILE_DEFINITIONS
    "HWY_DISABLED_TARGETS=(HWY_SSSE3|HWY_SSE4|HWY_SVE|HWY_SVE2|HWY_SVE_256|HWY_SVE2_128|HWY_AVX3|HWY_AVX3_DL)")
endif()
add_library(cube3core STATIC ${CUBE3_SOURCES})
target_include_directories(cube3core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_compile_options(cube3core PRIVATE ${CUBE3_WARNINGS})
target_include_directories(cube3core PRIVATE ${LIBDEFLATE_INCLUDE_DIR})
target_link_libraries(cube3core PUBLIC Threads::Threads hwy::hwy ${LIBDEFLATE_LIBRARY})

if(CUBE3_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  foreach(t ${CUBE3_TESTS})
    get_filename_component(name ${t} NAME_WE)
    add_executable(${name} ${t})
    target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
    target_compile_options(${name} PRIVATE ${CUBE3_WARNINGS})
    target_link_libraries(${name} PRIVATE cube3core GTest::gtest GTest::gtest_main)
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
  endforeach()
endif()
