# Libraries by layer (docs/API.md): an inference user links dedode::core only, which needs
# neither HDF5 nor Gloo nor SQLite; evaluation, training and the scene generator sit on top.
set(DEDODE_CORE_SOURCES
  io/zip_archive.cc io/pickle.cc io/checkpoint.cc io/npy.cc io/image.cc io/image_header.cc io/mat_allocation_limit.cc io/image_list.cc
  io/numpy_pickle.cc io/pickle_writer.cc io/colmap_model.cc io/colmap_model_text.cc io/colmap_model_binary.cc
  io/prior_detections.cc
  models/state_dict.cc models/presets.cc models/precision.cc models/vgg.cc models/conv_refiner.cc
  models/grad_checkpoint.cc models/cuda_autocast.cc
  models/detector.cc models/descriptor.cc models/fused_net.cc models/dinov2.cc models/load_preset.cc models/lightglue.cc
  kernels/depthwise.cc kernels/matmul.cc kernels/bilinear_taps.cc kernels/dual_softmax.cc kernels/onednn_vgg.cc
  kernels/gemm.cc kernels/attention.cc
  feature/keypoints.cc feature/describe.cc feature/matcher.cc feature/extractor.cc feature/opencv_adapters.cc
  feature/steerer.cc feature/steered_matcher.cc feature/steered_lightglue.cc feature/steered_feature_matcher.cc feature/lightglue_matcher.cc feature/feature_matcher.cc feature/pyramid_levels.cc feature/draw_matches.cc feature/draw_score_map.cc
  geometry/pose.cc geometry/rotation.cc geometry/pixel_convention.cc
  models/weights.cc models/download.cc util/sha256.cc util/device.cc util/allocator.cc util/progress.cc util/atomic_file.cc util/process_stats.cc util/launcher_env.cc util/interrupt.cc
)
set(DEDODE_EVAL_SOURCES
  eval/pose_pairs.cc eval/feature_cache.cc eval/pose_benchmark.cc
  eval/homography_benchmark.cc eval/homography_methods.cc eval/homography_pairs.cc
)
set(DEDODE_TRAIN_SOURCES
  train/megadepth_dataset.cc train/pair_batch.cc train/gt_warp.cc train/keypoint_loss.cc train/augment.cc
  train/distributed.cc train/descriptor_loss.cc train/homography_dataset.cc train/training_state.cc train/trainer.cc
  train/trainer_options.cc train/trainer_config.cc train/trainer_tasks.cc
  train/lightglue_forward.cc train/lightglue_gt.cc train/lightglue_loss.cc
  train/steer_augment.cc
)
set(DEDODE_SYNTH_SOURCES synth/scene_generator.cc synth/sparse_model.cc)
set(DEDODE_INTEROP_SOURCES
  interop/h5_parts.cc interop/features_h5.cc interop/extract_folder.cc interop/pairs.cc
  interop/matches_h5.cc interop/match_pairs.cc interop/exif_focal.cc interop/colmap_database.cc
  interop/colmap_import.cc
)

option(DEDODE_SHARED_LIBS "Build the dedode libraries as shared libraries" ON)
if(DEDODE_SHARED_LIBS)
  set(_dedode_lib_type SHARED)
else()
  set(_dedode_lib_type STATIC)
endif()
include(GNUInstallDirs)

add_library(dedode_core ${_dedode_lib_type} ${DEDODE_CORE_SOURCES})
target_include_directories(dedode_core PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/src>
                                              $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(dedode_core PUBLIC ${TORCH_LIBRARIES} ${OpenCV_LIBS} OpenMP::OpenMP_CXX
                      PRIVATE nlohmann_json::nlohmann_json ZLIB::ZLIB ${CMAKE_DL_LIBS})
add_library(dedode_eval ${_dedode_lib_type} ${DEDODE_EVAL_SOURCES})
target_link_libraries(dedode_eval PUBLIC dedode_core PRIVATE nlohmann_json::nlohmann_json)
set(DEDODE_LIBRARIES dedode_core dedode_eval)
# HDF5 files (io/h5_file: MegaDepth depth maps, hloc files): training, interop, the scene generator.
if(DEDODE_WITH_HDF5)
  add_library(dedode_hdf5 ${_dedode_lib_type} io/h5_file.cc io/h5_probe.cc io/depth_h5.cc)
  target_include_directories(dedode_hdf5 PRIVATE ${HDF5_INCLUDE_DIRS})
  target_link_libraries(dedode_hdf5 PUBLIC dedode_core PRIVATE ${HDF5_C_LIBRARIES})
  list(APPEND DEDODE_LIBRARIES dedode_hdf5)
endif()
if(DEDODE_BUILD_TRAIN)
  add_library(dedode_train ${_dedode_lib_type} ${DEDODE_TRAIN_SOURCES})
  target_link_libraries(dedode_train PUBLIC dedode_core PRIVATE dedode_hdf5 nlohmann_json::nlohmann_json)
  list(APPEND DEDODE_LIBRARIES dedode_train)
endif()
if(DEDODE_BUILD_SYNTH)
  add_library(dedode_synth ${_dedode_lib_type} ${DEDODE_SYNTH_SOURCES})
  target_link_libraries(dedode_synth PUBLIC dedode_eval PRIVATE dedode_hdf5 nlohmann_json::nlohmann_json)
  list(APPEND DEDODE_LIBRARIES dedode_synth)
endif()
# hloc files (HDF5) and COLMAP databases (SQLite): `dedode extract / match-pairs / colmap / sfm`.
if(DEDODE_BUILD_INTEROP)
  find_package(SQLite3 REQUIRED)
  add_library(dedode_interop ${_dedode_lib_type} ${DEDODE_INTEROP_SOURCES})
  target_link_libraries(dedode_interop PUBLIC dedode_core dedode_hdf5 PRIVATE SQLite::SQLite3)
  list(APPEND DEDODE_LIBRARIES dedode_interop)
endif()
foreach(_lib ${DEDODE_LIBRARIES})
  string(REPLACE "dedode_" "" _short ${_lib})
  add_library(dedode::${_short} ALIAS ${_lib})
  # No per-library export macro (-D<lib>_EXPORTS): every target then compiles with the same
  # definitions and -fPIC, so they all share dedode_core's precompiled header.
  set_target_properties(${_lib} PROPERTIES EXPORT_NAME ${_short} VERSION ${PROJECT_VERSION}
                                           SOVERSION ${PROJECT_VERSION_MAJOR}.${PROJECT_VERSION_MINOR}
                                           DEFINE_SYMBOL "" POSITION_INDEPENDENT_CODE ON)
endforeach()

# Downloads of official weights (--download, models/download.h) through libcurl, when found.
find_package(CURL QUIET)
if(CURL_FOUND)
  target_link_libraries(dedode_core PRIVATE CURL::libcurl)
  set(_dedode_curl 1)
else()
  message(WARNING "libcurl not found (apt-get install libcurl4-openssl-dev): --download is disabled")
  set(_dedode_curl 0)
endif()
if(DEDODE_BUILD_TRAIN)
  # c10d's Gloo process group lives in libtorch; its headers need Debian's libgloo-dev (or a
  # libtorch that ships include/gloo). Without them multi-process training is refused.
  find_path(GLOO_INCLUDE_DIR gloo/context.h HINTS ${TORCH_INSTALL_PREFIX}/include)
  find_library(GLOO_LIBRARY gloo)
  if(GLOO_INCLUDE_DIR)
    target_include_directories(dedode_train PRIVATE ${GLOO_INCLUDE_DIR})
    if(GLOO_LIBRARY)
      target_link_libraries(dedode_train PRIVATE ${GLOO_LIBRARY})
    endif()
    set_source_files_properties(train/distributed.cc PROPERTIES COMPILE_DEFINITIONS "USE_C10D_GLOO;DEDODE_HAVE_GLOO"
                                SKIP_PRECOMPILE_HEADERS ON)
  else()
    message(WARNING "gloo headers not found (apt-get install libgloo-dev): data-parallel training disabled")
    set_source_files_properties(train/distributed.cc PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
  endif()
endif()
# oneDNN called directly (Winograd encoder, kernels/onednn_vgg.h). Debian's libtorch links the
# system libdnnl, so the headers of the same library (libdnnl-dev) are safe to use with it; an
# official libtorch bundles its own oneDNN, so AUTO leaves it off there.
set(DEDODE_WITH_ONEDNN AUTO CACHE STRING "Call oneDNN directly for the Winograd encoder: AUTO (on with Debian's libtorch), ON, OFF")
set_property(CACHE DEDODE_WITH_ONEDNN PROPERTY STRINGS AUTO ON OFF)
string(TOUPPER "${DEDODE_WITH_ONEDNN}" _dedode_onednn_mode)
if(_dedode_onednn_mode MATCHES "^(1|TRUE|YES)$")
  set(_dedode_onednn_mode ON)
elseif(_dedode_onednn_mode MATCHES "^(0|FALSE|NO)$")
  set(_dedode_onednn_mode OFF)
endif()
if(NOT _dedode_onednn_mode MATCHES "^(AUTO|ON|OFF)$")
  message(FATAL_ERROR "DEDODE_WITH_ONEDNN must be AUTO, ON or OFF, got '${DEDODE_WITH_ONEDNN}'")
endif()
set(_dedode_onednn OFF)
if(_dedode_onednn_mode STREQUAL "ON" OR (_dedode_onednn_mode STREQUAL "AUTO" AND TORCH_INSTALL_PREFIX STREQUAL "/usr"))
  find_path(DNNL_INCLUDE_DIR oneapi/dnnl/dnnl.hpp)
  find_library(DNNL_LIBRARY NAMES dnnl)
  set(_dnnl_major "")
  if(DNNL_INCLUDE_DIR AND EXISTS "${DNNL_INCLUDE_DIR}/oneapi/dnnl/dnnl_version.h")
    file(STRINGS "${DNNL_INCLUDE_DIR}/oneapi/dnnl/dnnl_version.h" _dnnl_major REGEX "#define DNNL_VERSION_MAJOR ")
    string(REGEX REPLACE ".*DNNL_VERSION_MAJOR ([0-9]+).*" "\\1" _dnnl_major "${_dnnl_major}")
  endif()
  if(DNNL_INCLUDE_DIR AND DNNL_LIBRARY AND _dnnl_major STREQUAL "2")
    set(_dedode_onednn ON)
    if(NOT TORCH_INSTALL_PREFIX STREQUAL "/usr")
      message(WARNING "DEDODE_WITH_ONEDNN=ON with a libtorch outside /usr: it must use this same oneDNN "
                      "(${DNNL_LIBRARY}); an official libtorch bundles its own")
    endif()
  elseif(_dedode_onednn_mode STREQUAL "ON")
    message(FATAL_ERROR "DEDODE_WITH_ONEDNN=ON needs oneDNN 2.x headers and library (apt-get install libdnnl-dev); "
                        "found include '${DNNL_INCLUDE_DIR}', library '${DNNL_LIBRARY}', major version '${_dnnl_major}'")
  else()
    message(WARNING "oneDNN 2.x headers not found (apt-get install libdnnl-dev): the Winograd encoder is disabled")
  endif()
endif()
if(_dedode_onednn)
  target_include_directories(dedode_core PRIVATE ${DNNL_INCLUDE_DIR})
  target_link_libraries(dedode_core PRIVATE ${DNNL_LIBRARY})
endif()
# A generated header, not a -D flag, so the shared precompiled header stays valid.
if(_dedode_onednn)
  set(_dedode_onednn_value 1)
else()
  set(_dedode_onednn_value 0)
endif()
file(GENERATE OUTPUT ${CMAKE_BINARY_DIR}/generated/dedode/build_config.h CONTENT
"#pragma once
#define DEDODE_HAVE_ONEDNN ${_dedode_onednn_value}
#define DEDODE_HAVE_CURL ${_dedode_curl}
#define DEDODE_HAVE_TRAIN $<BOOL:${DEDODE_BUILD_TRAIN}>
#define DEDODE_HAVE_INTEROP $<BOOL:${DEDODE_BUILD_INTEROP}>
#define DEDODE_HAVE_SYNTH $<BOOL:${DEDODE_BUILD_SYNTH}>
")
# Where the bundled compact models are found (models/weights.h BundledModelDirs): the source
# tree for a build-tree binary, share/dedode/models under the install prefix. A header of
# its own, included by models/weights.cc only, so the absolute paths reach one file.
# The models relative to the installed library (lib/ or a multiarch lib/x86_64-linux-gnu/).
file(RELATIVE_PATH _dedode_lib_to_models "${CMAKE_INSTALL_FULL_LIBDIR}" "${CMAKE_INSTALL_FULL_DATADIR}/dedode/models")
file(GENERATE OUTPUT ${CMAKE_BINARY_DIR}/generated/dedode/model_dirs.h CONTENT
"#pragma once
#define DEDODE_SOURCE_MODELS_DIR \"${PROJECT_SOURCE_DIR}/models\"
#define DEDODE_INSTALL_MODELS_DIR \"${CMAKE_INSTALL_FULL_DATADIR}/dedode/models\"
#define DEDODE_LIBDIR_TO_MODELS_DIR \"${_dedode_lib_to_models}\"
")
foreach(_lib ${DEDODE_LIBRARIES})
  target_include_directories(${_lib} PRIVATE $<BUILD_INTERFACE:${CMAKE_BINARY_DIR}/generated>)
endforeach()
message(STATUS "dedode: oneDNN Winograd encoder ${_dedode_onednn}, downloads (libcurl) ${CURL_FOUND}, "
               "${_dedode_lib_type} libraries")
if(DEDODE_WITH_NCCL AND DEDODE_BUILD_TRAIN)
  target_compile_definitions(dedode_train PRIVATE DEDODE_WITH_NCCL USE_C10D_NCCL)
endif()
if(DEDODE_USE_PCH)
  target_precompile_headers(dedode_core PRIVATE <torch/nn/module.h> <ATen/ATen.h>)
  foreach(_lib ${DEDODE_LIBRARIES})
    if(_lib STREQUAL "dedode_core")
      continue()
    endif()
    target_precompile_headers(${_lib} REUSE_FROM dedode_core)
  endforeach()
  # ccache hashes a precompiled header's bytes, which differ between build folders, so a
  # clean clone elsewhere would never hit. With sloppiness pch_external_checksum
  # (scripts/ccache_env.sh) it hashes this .sum file instead: the compiler, the flags and
  # the libtorch headers the PCH is made of (their version and top-level files).
  string(TOUPPER "${CMAKE_BUILD_TYPE}" _bt)
  set(_pch_id "${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION} ${CMAKE_BUILD_TYPE} ${CMAKE_CXX_FLAGS} "
              "${CMAKE_CXX_FLAGS_${_bt}} ${Torch_VERSION} ${TORCH_CXX_FLAGS}")
  foreach(_h torch/csrc/api/include/torch/version.h torch/csrc/api/include/torch/nn/module.h ATen/ATen.h ATen/Functions.h)
    foreach(_dir ${TORCH_INCLUDE_DIRS})
      if(EXISTS "${_dir}/${_h}")
        file(SHA256 "${_dir}/${_h}" _sha)
        string(APPEND _pch_id " ${_h}=${_sha}")
        break()
      endif()
    endforeach()
  endforeach()
  string(SHA256 _pch_sum "${_pch_id}")
  file(WRITE "${CMAKE_CURRENT_BINARY_DIR}/CMakeFiles/dedode_core.dir/cmake_pch.hxx.gch.sum" "${_pch_sum}\n")
endif()

# The CLI: the subcommands of the libraries this build has (exe/dedode.cc registers them).
set(DEDODE_CLI_SOURCES exe/dedode.cc exe/cmd_info.cc exe/cmd_detect.cc exe/cmd_match.cc exe/cmd_eval.cc exe/cmd_bench.cc
  exe/cmd_bench_match.cc exe/cmd_prep_detections.cc exe/progress_printer.cc exe/common.cc)
set(DEDODE_CLI_LIBRARIES dedode_core dedode_eval)
if(DEDODE_BUILD_TRAIN)
  list(APPEND DEDODE_CLI_SOURCES exe/cmd_train.cc)
  list(APPEND DEDODE_CLI_LIBRARIES dedode_train)
endif()
if(DEDODE_BUILD_SYNTH)
  list(APPEND DEDODE_CLI_SOURCES exe/cmd_synth.cc)
  list(APPEND DEDODE_CLI_LIBRARIES dedode_synth)
endif()
if(DEDODE_BUILD_INTEROP)
  list(APPEND DEDODE_CLI_SOURCES exe/cmd_extract.cc exe/cmd_match_pairs.cc exe/cmd_colmap.cc)
  list(APPEND DEDODE_CLI_LIBRARIES dedode_interop)
endif()
add_executable(dedode_cli ${DEDODE_CLI_SOURCES})
set_target_properties(dedode_cli PROPERTIES OUTPUT_NAME dedode)
target_include_directories(dedode_cli PRIVATE ${CMAKE_BINARY_DIR}/generated)
target_link_libraries(dedode_cli PRIVATE ${DEDODE_CLI_LIBRARIES} nlohmann_json::nlohmann_json)
if(DEDODE_USE_PCH)
  target_precompile_headers(dedode_cli REUSE_FROM dedode_core)
  target_compile_options(dedode_cli PRIVATE -fPIC)  # as the PCH (Debian's gcc defaults to -fPIE otherwise)
endif()

# `cmake --install`: the CLI, the libraries with their headers and a CMake package
# (find_package(dedode) -> dedode::core, dedode::eval, dedode::train, dedode::synth), and the
# bundled models. Installed binaries find the libraries through $ORIGIN/../lib and libtorch
# where it was linked.
file(RELATIVE_PATH _dedode_rel_lib "${CMAKE_INSTALL_FULL_BINDIR}" "${CMAKE_INSTALL_FULL_LIBDIR}")
set_target_properties(dedode_cli ${DEDODE_LIBRARIES} PROPERTIES INSTALL_RPATH_USE_LINK_PATH ON)
set_target_properties(dedode_cli PROPERTIES INSTALL_RPATH "$ORIGIN/${_dedode_rel_lib}")
set_target_properties(${DEDODE_LIBRARIES} PROPERTIES INSTALL_RPATH "$ORIGIN")
install(TARGETS dedode_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS ${DEDODE_LIBRARIES} EXPORT dedodeTargets
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/dedode
        FILES_MATCHING PATTERN "*.h" PATTERN "*_test.h" EXCLUDE PATTERN "*_internal.h" EXCLUDE PATTERN "testdata" EXCLUDE
        PATTERN "exe" EXCLUDE PATTERN "fuzz" EXCLUDE PATTERN "test_*.h" EXCLUDE PATTERN "bench_main.h" EXCLUDE)
install(FILES ${CMAKE_BINARY_DIR}/generated/dedode/build_config.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/dedode)
install(FILES ${PROJECT_SOURCE_DIR}/models/dedode_detector_S.pth ${PROJECT_SOURCE_DIR}/models/dedode_descriptor_S.pth
              ${PROJECT_SOURCE_DIR}/models/dedode_descriptor_S_upright.pth
        DESTINATION ${CMAKE_INSTALL_DATADIR}/dedode/models)
if(EXISTS ${PROJECT_SOURCE_DIR}/models/dedode_lightglue_S.pth)
  install(FILES ${PROJECT_SOURCE_DIR}/models/dedode_lightglue_S.pth DESTINATION ${CMAKE_INSTALL_DATADIR}/dedode/models)
endif()
set(_dedode_cmake_dir ${CMAKE_INSTALL_LIBDIR}/cmake/dedode)
install(EXPORT dedodeTargets NAMESPACE dedode:: DESTINATION ${_dedode_cmake_dir})
include(CMakePackageConfigHelpers)
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/dedodeConfig.cmake.in
                              ${CMAKE_BINARY_DIR}/dedodeConfig.cmake INSTALL_DESTINATION ${_dedode_cmake_dir})
write_basic_package_version_file(${CMAKE_BINARY_DIR}/dedodeConfigVersion.cmake COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_BINARY_DIR}/dedodeConfig.cmake ${CMAKE_BINARY_DIR}/dedodeConfigVersion.cmake
        DESTINATION ${_dedode_cmake_dir})

if(DEDODE_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  # Two suites: dedode_core_tests (readers, networks, kernels, features, geometry, util, eval;
  # label "core") needs no CLI and runs under the sanitizers in CI; dedode_tests (CLI,
  # training, scenes; label "app") adds the end-to-end paths.
  set(DEDODE_CORE_TESTS
    io/zip_archive_test.cc
    io/pickle_test.cc
    io/checkpoint_test.cc
    io/npy_test.cc
    io/image_test.cc io/image_header_test.cc io/mat_allocation_limit_test.cc io/image_list_test.cc
    models/detector_test.cc
    models/descriptor_test.cc
    models/grad_checkpoint_test.cc
    feature/keypoints_test.cc
    feature/matcher_test.cc
    feature/pyramid_levels_test.cc
    feature/steered_matcher_test.cc
    models/weights_test.cc
    models/download_test.cc
    util/device_test.cc util/launcher_env_test.cc util/interrupt_test.cc util/test_util_test.cc
    models/load_preset_test.cc
    feature/extractor_test.cc
    feature/draw_score_map_test.cc
    feature/draw_matches_test.cc
    feature/opencv_adapters_test.cc
    io/numpy_pickle_test.cc
    geometry/pose_test.cc
    eval/pose_pairs_test.cc
    eval/homography_benchmark_test.cc
    io/pickle_writer_test.cc
    models/fused_net_test.cc
    kernels/bilinear_taps_test.cc
    kernels/onednn_vgg_test.cc
    util/allocator_test.cc
    models/dinov2_test.cc
    models/descriptor_g_test.cc
    io/colmap_model_test.cc
    io/prior_detections_test.cc
    kernels/attention_test.cc
    feature/lightglue_matcher_test.cc
    feature/steered_lightglue_test.cc
    feature/steered_feature_matcher_test.cc
    models/small_parity_test.cc
  )
  set(DEDODE_CORE_TEST_LIBRARIES dedode_test_util dedode_core dedode_eval)
  if(DEDODE_WITH_HDF5)
    list(APPEND DEDODE_CORE_TESTS io/depth_h5_test.cc)
    list(APPEND DEDODE_CORE_TEST_LIBRARIES dedode_hdf5)
  endif()
  if(DEDODE_BUILD_INTEROP)
    list(APPEND DEDODE_CORE_TESTS io/hostile_inputs_test.cc interop/features_h5_test.cc interop/h5_parts_test.cc
         interop/pairs_test.cc interop/exif_focal_test.cc interop/colmap_database_test.cc interop/colmap_import_test.cc
         interop/extract_folder_test.cc)
    list(APPEND DEDODE_CORE_TEST_LIBRARIES dedode_interop SQLite::SQLite3)
  endif()
  set(DEDODE_APP_TESTS
    exe/cli_test.cc
    exe/default_model_test.cc
    synth/scene_generator_test.cc
    train/keypoint_loss_test.cc
    train/augment_test.cc
    synth/sparse_model_test.cc
    train/trainer_test.cc
    train/descriptor_loss_test.cc
    train/homography_dataset_test.cc
    train/steer_augment_test.cc
    train/small_parity_loss_test.cc
    train/lightglue_loss_test.cc
    exe/interop_cli_test.cc
    exe/crash_safety_test.cc exe/full_disk_test.cc
  )
  add_library(dedode_test_util STATIC util/test_util.cc util/test_signals.cc)
  target_link_libraries(dedode_test_util PUBLIC dedode_core GTest::gtest)
  target_include_directories(dedode_test_util PRIVATE ${CMAKE_BINARY_DIR}/generated)
  add_executable(dedode_core_tests ${DEDODE_CORE_TESTS})
  target_link_libraries(dedode_core_tests PRIVATE ${DEDODE_CORE_TEST_LIBRARIES} nlohmann_json::nlohmann_json GTest::gtest
                        GTest::gtest_main)
  set(DEDODE_TEST_TARGETS dedode_test_util dedode_core_tests)
  # The end-to-end suite needs every part (the CLI with all its subcommands).
  if(DEDODE_BUILD_TRAIN AND DEDODE_BUILD_INTEROP AND DEDODE_BUILD_SYNTH)
    add_executable(dedode_tests ${DEDODE_APP_TESTS})
    target_link_libraries(dedode_tests PRIVATE dedode_test_util dedode_core dedode_hdf5 dedode_eval dedode_train
                          dedode_interop dedode_synth nlohmann_json::nlohmann_json GTest::gtest GTest::gtest_main)
    add_dependencies(dedode_tests dedode_cli)
    list(APPEND DEDODE_TEST_TARGETS dedode_tests)
  else()
    message(STATUS "dedode: the end-to-end suite (dedode_tests) needs DEDODE_BUILD_TRAIN, _INTEROP and _SYNTH")
  endif()
  # Paths go through a generated header, not -D flags, so the shared PCH stays valid.
  file(GENERATE OUTPUT ${CMAKE_BINARY_DIR}/generated/dedode/test_paths.h CONTENT
"#pragma once
#define DEDODE_SHARED_DIR \"${DEDODE_SHARED_DIR}\"
#define DEDODE_CLI_PATH \"$<TARGET_FILE:dedode_cli>\"
#define DEDODE_SOURCE_DIR \"${CMAKE_SOURCE_DIR}\"
")
  foreach(_t ${DEDODE_TEST_TARGETS})
    target_include_directories(${_t} PRIVATE ${CMAKE_BINARY_DIR}/generated)
    if(DEDODE_USE_PCH)
      target_precompile_headers(${_t} REUSE_FROM dedode_core)
      target_compile_options(${_t} PRIVATE -fPIC)
    endif()
  endforeach()
  include(GoogleTest)
  # Tests that read ../shared (the full-size official fixtures and the photo sets; suites
  # named *Shared) also carry the label "shared"; without the folder they skip
  # (util/test_util.h DEDODE_REQUIRE_SHARED): `ctest -LE shared` runs the rest.
  foreach(_suite core app)
    set(_exe dedode_core_tests)
    if(_suite STREQUAL "app")
      set(_exe dedode_tests)
    endif()
    if(TARGET ${_exe})
      gtest_discover_tests(${_exe} TEST_FILTER "-*Shared.*" DISCOVERY_TIMEOUT 120
                           PROPERTIES TIMEOUT 600 LABELS ${_suite})
      gtest_discover_tests(${_exe} TEST_FILTER "*Shared.*" DISCOVERY_TIMEOUT 120
                           PROPERTIES TIMEOUT 600 LABELS "${_suite};shared")
    endif()
  endforeach()
endif()

# The Python module dedode_cpp (pybind11, Debian pybind11-dev + python3-dev): AUTO builds it
# when pybind11 is found, ON requires it (scripts/test.sh), OFF skips it.
set(DEDODE_BUILD_PYTHON AUTO CACHE STRING "Build the Python package dedode_cpp: AUTO | ON | OFF")
if(NOT DEDODE_BUILD_PYTHON STREQUAL "OFF" AND NOT DEDODE_BUILD_FUZZERS)
  set(PYBIND11_FINDPYTHON ON)
  # Debian's python3 (where python3-numpy, python3-torch and pybind11-dev are), not one found
  # first on PATH (pyenv, conda); -DPython_EXECUTABLE=... picks another.
  if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
    set(Python_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "The Python the dedode_cpp module is built for")
  endif()
  if(DEDODE_BUILD_PYTHON STREQUAL "ON")
    find_package(pybind11 CONFIG REQUIRED)
  else()
    find_package(pybind11 CONFIG QUIET)
  endif()
  if(pybind11_FOUND)
    add_subdirectory(python)
    message(STATUS "dedode: Python package dedode_cpp (pybind11 ${pybind11_VERSION}, ${Python_EXECUTABLE})")
  else()
    message(STATUS "dedode: pybind11 not found, the Python package is not built (apt-get install pybind11-dev)")
  endif()
endif()

# Micro-benchmarks (Google Benchmark, Debian libbenchmark-dev), separate from the tests.
if(DEDODE_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_executable(dedode_decoder_bench kernels/decoder_block_bench.cc)
  target_link_libraries(dedode_decoder_bench PRIVATE dedode_core benchmark::benchmark)
  add_executable(dedode_dinov2_bench models/dinov2_bench.cc)
  target_link_libraries(dedode_dinov2_bench PRIVATE dedode_core benchmark::benchmark)
  if(DEDODE_USE_PCH)
    target_precompile_headers(dedode_decoder_bench REUSE_FROM dedode_core)
    target_precompile_headers(dedode_dinov2_bench REUSE_FROM dedode_core)
  endif()
endif()

# libFuzzer targets (scripts/ci/fuzz.sh builds them with clang and ASan/UBSan). The readers
# under test are compiled into a small library of their own so the fuzz build does not
# compile the whole project with instrumentation.
if(DEDODE_BUILD_FUZZERS)
  add_library(dedode_readers STATIC
    io/zip_archive.cc io/pickle.cc io/checkpoint.cc io/npy.cc io/image.cc io/image_header.cc io/mat_allocation_limit.cc
    io/numpy_pickle.cc io/pickle_writer.cc eval/pose_pairs.cc geometry/pose.cc
    io/colmap_model.cc io/colmap_model_text.cc io/colmap_model_binary.cc geometry/rotation.cc io/prior_detections.cc
    interop/exif_focal.cc util/atomic_file.cc)
  target_include_directories(dedode_readers PUBLIC ${CMAKE_SOURCE_DIR}/src)
  target_link_libraries(dedode_readers PUBLIC ${TORCH_LIBRARIES} ${OpenCV_LIBS} nlohmann_json::nlohmann_json ZLIB::ZLIB)
  target_compile_options(dedode_readers PRIVATE -fsanitize=fuzzer-no-link)
  foreach(t pickle checkpoint npy scene image)
    add_executable(fuzz_${t} fuzz/fuzz_${t}.cc)
    target_link_libraries(fuzz_${t} PRIVATE dedode_readers)
    target_compile_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
    target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
  endforeach()
  # The interop readers (hloc h5 files, pairs files) and steerer files: their sources and
  # what they call, nothing more (training configs would pull in the whole trainer).
  add_library(dedode_interop_readers STATIC
    interop/pairs.cc interop/features_h5.cc interop/matches_h5.cc interop/h5_parts.cc io/h5_file.cc io/h5_probe.cc
    geometry/pixel_convention.cc feature/steerer.cc models/weights.cc)
  target_include_directories(dedode_interop_readers PUBLIC ${CMAKE_SOURCE_DIR}/src PRIVATE ${HDF5_INCLUDE_DIRS}
                             ${CMAKE_BINARY_DIR}/generated)
  target_link_libraries(dedode_interop_readers PUBLIC dedode_readers ${HDF5_C_LIBRARIES} ${CMAKE_DL_LIBS})
  target_compile_options(dedode_interop_readers PRIVATE -fsanitize=fuzzer-no-link)
  add_executable(fuzz_interop fuzz/fuzz_interop.cc)
  target_link_libraries(fuzz_interop PRIVATE dedode_interop_readers)
  target_compile_options(fuzz_interop PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_interop PRIVATE -fsanitize=fuzzer)
  # Training configs and LightGlue weight files: the config reader and the LightGlue module
  # with what they call.
  add_library(dedode_model_file_readers STATIC
    train/trainer_config.cc train/trainer_options.cc train/descriptor_loss.cc train/distributed.cc
    train/homography_dataset.cc train/keypoint_loss.cc train/lightglue_gt.cc train/lightglue_loss.cc
    train/megadepth_dataset.cc train/steer_augment.cc train/augment.cc train/gt_warp.cc train/lightglue_forward.cc
    feature/keypoints.cc io/image_list.cc io/depth_h5.cc models/precision.cc util/device.cc models/lightglue.cc
    models/presets.cc models/state_dict.cc)
  target_include_directories(dedode_model_file_readers PUBLIC ${CMAKE_SOURCE_DIR}/src PRIVATE
                             ${CMAKE_BINARY_DIR}/generated)
  target_link_libraries(dedode_model_file_readers PUBLIC dedode_interop_readers)
  target_compile_options(dedode_model_file_readers PRIVATE -fsanitize=fuzzer-no-link)
  add_executable(fuzz_model_files fuzz/fuzz_model_files.cc)
  target_link_libraries(fuzz_model_files PRIVATE dedode_model_file_readers)
  target_compile_options(fuzz_model_files PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_model_files PRIVATE -fsanitize=fuzzer)
endif()
