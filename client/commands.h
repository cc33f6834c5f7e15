// The client's commands (docs/api.md, "The client"). Each returns the process's exit status
// (client_error.h) or throws ClientError.
#pragma once

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "http_client.h"
#include "radbake.pb.h"

namespace radbake::client {

struct SubmitOptions {
  std::filesystem::path scene;
  std::vector<std::string> settings;  // "key=value", split on the first '='
  std::int32_t priority = 0;
  std::optional<std::string> name;    // the scene's file name when not given
  bool wait = false;
  std::filesystem::path out_dir;      // empty: fetch nothing; else implies wait
  bool json = false;
};

int submit_command(const HttpClient& http, const SubmitOptions& options);
int watch_command(const HttpClient& http, const std::string& job_id, bool json);
int status_command(const HttpClient& http, const std::string& job_id, bool json);
int fetch_command(const HttpClient& http, const std::string& job_id, const std::filesystem::path& out_dir);
int cancel_command(const HttpClient& http, const std::string& job_id);
int list_command(const HttpClient& http, const std::string& state_filter, bool json);
// Packs a .gltf and the files it names (beside it) into the GLB `out` (gltf_pack.h's rules).
int pack_command(const std::filesystem::path& scene, const std::filesystem::path& out);

// Shared by the commands.

// "/v1/jobs/{id}" with the id percent-encoded.
std::string job_path(std::string_view job_id);
// GET /v1/jobs/{id}, with the retries; 404 is ClientError(kExitRefused).
v1::JobStatus get_status(const HttpClient& http, std::string_view job_id);
// Parses a JobStatus answer; ClientError(kExitUnreachable) naming `what` when it is not one.
v1::JobStatus parse_status(std::string_view body, const std::string& what);
// 0 converged, 2 failed, 3 cancelled, 4 stopped (and 0 for a job not finished).
int exit_code_for(const v1::JobStatus& status);
// Watches the job's event stream to its end (see watch.cpp) and returns the final status,
// after printing the summary line on stderr.
v1::JobStatus watch_job(const HttpClient& http, const std::string& job_id, bool json);
// Writes every result of `status` into out_dir (created when missing), each under a temporary
// name first and renamed, and prints each path on `paths_out`.
void fetch_results(const HttpClient& http, const v1::JobStatus& status, const std::filesystem::path& out_dir,
                   std::FILE* paths_out);

}  // namespace radbake::client
