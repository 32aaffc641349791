# Every dependency is a Debian 12 package; a missing one stops configuration with the package
# name to install (setup.sh installs them all).

function(fusion_missing what debian_package)
  message(FATAL_ERROR
    "fusiond: ${what} was not found. Install the Debian package '${debian_package}' "
    "(apt-get install ${debian_package}) or run setup.sh, which installs everything.")
endfunction()

find_package(PkgConfig)
if(NOT PkgConfig_FOUND)
  fusion_missing("pkg-config" "pkg-config")
endif()

find_package(Threads REQUIRED)

find_package(Vulkan QUIET)
if(NOT Vulkan_FOUND)
  fusion_missing("the Vulkan loader and headers" "libvulkan-dev")
endif()

find_program(GLSLANG_VALIDATOR glslangValidator)
if(NOT GLSLANG_VALIDATOR)
  fusion_missing("glslangValidator (GLSL to SPIR-V compiler)" "glslang-tools")
endif()

find_package(OpenMesh QUIET)
if(NOT OpenMesh_FOUND)
  fusion_missing("OpenMesh" "libopenmesh-dev")
endif()

find_package(Eigen3 3.3 QUIET NO_MODULE)
if(NOT Eigen3_FOUND)
  fusion_missing("Eigen 3" "libeigen3-dev")
endif()

find_package(nlohmann_json 3.10 QUIET)
if(NOT nlohmann_json_FOUND)
  fusion_missing("nlohmann-json" "nlohmann-json3-dev")
endif()

pkg_check_modules(LIBUSB QUIET IMPORTED_TARGET libusb-1.0)
if(NOT LIBUSB_FOUND)
  fusion_missing("libusb-1.0" "libusb-1.0-0-dev")
endif()

# Debian's cpp-httplib ships only a .pc file; its Cflags carry the feature defines
# (OpenSSL, zlib, brotli) that every translation unit must agree on.
pkg_check_modules(HTTPLIB QUIET IMPORTED_TARGET cpp-httplib)
if(NOT HTTPLIB_FOUND)
  fusion_missing("cpp-httplib" "libcpp-httplib-dev")
endif()

find_package(SQLite3 QUIET)
if(NOT SQLite3_FOUND)
  fusion_missing("SQLite 3" "libsqlite3-dev")
endif()

# PostgreSQL's client library, for the multi-node record store (fusiond --store postgresql://).
pkg_check_modules(LIBPQ QUIET IMPORTED_TARGET libpq)
if(NOT LIBPQ_FOUND)
  fusion_missing("libpq" "libpq-dev")
endif()

# libcurl (OpenSSL flavour) for the S3 blob store (fusiond --blobs s3://); its SigV4 signature is
# computed with OpenSSL's libcrypto, which libcurl4-openssl-dev pulls in.
find_package(CURL QUIET)
if(NOT CURL_FOUND)
  fusion_missing("libcurl" "libcurl4-openssl-dev")
endif()
find_package(OpenSSL QUIET COMPONENTS Crypto)
if(NOT OpenSSL_FOUND)
  fusion_missing("OpenSSL's libcrypto" "libssl-dev")
endif()

find_package(PNG QUIET)
if(NOT PNG_FOUND)
  fusion_missing("libpng" "libpng-dev")
endif()

find_package(JPEG QUIET)
if(NOT JPEG_FOUND)
  fusion_missing("libjpeg-turbo" "libjpeg62-turbo-dev")
endif()

if(FUSION_BUILD_TESTS)
  find_package(GTest QUIET)
  if(NOT GTest_FOUND)
    fusion_missing("GoogleTest" "libgtest-dev")
  endif()
endif()
