// SHA-256 as lower-case hex (OpenSSL's EVP): content keys (job_service.cpp) and the digests the
// job store keeps of every result file to check it before it is served (job_store.cpp).
#pragma once

#include <filesystem>
#include <string>
#include <string_view>

namespace radbake::service {

std::string sha256_hex(std::string_view bytes);
// The file's digest, read in blocks; throws std::runtime_error when it cannot be read.
std::string sha256_file_hex(const std::filesystem::path& file);

}  // namespace radbake::service
