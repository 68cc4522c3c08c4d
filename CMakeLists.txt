# Root build: the C++ core (core_cpp/), the pybind11 module cube3._core and the
# gRPC code generated from proto/. Driven by scikit-build-core (`pip install .`)
# or directly by CMake for the in-place developer build (`make dev`).
cmake_minimum_required(VERSION 3.20)
project(cube3 VERSION 0.1.0 LANGUAGES CXX)

option(CUBE3_BUILD_TESTS "Build the GoogleTest unit tests (ctest)" OFF)
option(CUBE3_BUILD_PYTHON "Build the pybind11 module and generated gRPC code" ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
option(CUBE3_INPLACE "Put _core and the generated gRPC code into the source tree (developer build)" OFF)

add_subdirectory(core_cpp)

if(CUBE3_BUILD_PYTHON)
  find_package(Python 3.10 COMPONENTS Interpreter Development.Module REQUIRED)
  find_package(pybind11 CONFIG REQUIRED)

  file(GLOB CUBE3_BIND_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/core_cpp/python/*.cpp)
  pybind11_add_module(_core MODULE ${CUBE3_BIND_SOURCES})
  target_link_libraries(_core PRIVATE cube3core)
  target_compile_options(_core PRIVATE ${CUBE3_WARNINGS})

  # gRPC stubs, generated at build time from proto/ into the wire package cube3_wire (never hand-edited).
  file(GLOB_RECURSE CUBE3_PROTOS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/proto/*.proto)
  if(CUBE3_INPLACE)
    set(CUBE3_PYGEN ${CMAKE_CURRENT_SOURCE_DIR}/proto)
    set_target_properties(_core PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/core_cpp/python/cube3)
  else()
    set(CUBE3_PYGEN ${CMAKE_CURRENT_BINARY_DIR}/pygen)
  endif()
  set(CUBE3_PROTO_STAMP ${CMAKE_CURRENT_BINARY_DIR}/protos.stamp)
  add_custom_command(
    OUTPUT ${CUBE3_PROTO_STAMP}
    COMMAND ${Python_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/scripts/gen_wire.py ${CMAKE_CURRENT_SOURCE_DIR}/proto ${CUBE3_PYGEN}
    COMMAND ${CMAKE_COMMAND} -E touch ${CUBE3_PROTO_STAMP}
    DEPENDS ${CUBE3_PROTOS} ${CMAKE_CURRENT_SOURCE_DIR}/scripts/gen_wire.py
    COMMENT "Generating the wire package's gRPC stubs from proto/"
    VERBATIM)
  add_custom_target(cube3_protos ALL DEPENDS ${CUBE3_PROTO_STAMP})

  if(NOT CUBE3_INPLACE)
    install(TARGETS _core LIBRARY DESTINATION cube3)
    install(DIRECTORY ${CUBE3_PYGEN}/cube3_wire/v1 DESTINATION cube3_wire)
    install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/bench/ DESTINATION cube3_bench
            FILES_MATCHING PATTERN "*.py" PATTERN "py.typed" PATTERN "__pycache__" EXCLUDE PATTERN "results" EXCLUDE)
  endif()
endif()
