#include "commands.h"

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <random>
#include <set>
#include <system_error>

#include "client_error.h"
#include "gltf_pack.h"
#include "wire.h"

namespace radbake::client {
namespace {

namespace http = boost::beast::http;

std::string random_hex(std::size_t digits) {
  static constexpr char kHex[] = "0123456789abcdef";
  std::random_device device;
  std::string text;
  while (text.size() < digits) {
    auto bits = device();
    for (int nibble = 0; nibble < 8 && text.size() < digits; ++nibble, bits >>= 4) text += kHex[bits & 0xF];
  }
  return text;
}

std::string read_file(const std::filesystem::path& path, std::string_view what) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec))
    throw ClientError(kExitUsage, "radbake: cannot read " + std::string(what) + " " + path.string() + ": " +
                                      (std::filesystem::exists(path, ec) ? "not a regular file" : "no such file"));
  std::ifstream file(path, std::ios::binary);
  if (!file.is_open())
    throw ClientError(kExitUsage, "radbake: cannot open " + std::string(what) + " " + path.string() + ": " +
                                      std::generic_category().message(errno));
  std::string bytes((std::istreambuf_iterator<char>(file)), std::istreambuf_iterator<char>());
  if (!file && !file.eof()) throw ClientError(kExitUsage, "radbake: cannot read " + std::string(what) + " " + path.string());
  return bytes;
}

// A .gltf's JSON packed with the files it names; the packer's refusal is a usage error.
static std::vector<std::uint8_t> pack_scene(const std::filesystem::path& path, std::string_view json_text) {
  try {
    return pack_gltf(json_text, path.parent_path(), path.string());
  } catch (const GltfPackError& e) {
    throw ClientError(kExitUsage, std::string("radbake: ") + e.what());
  }
}

void create_out_dir(const std::filesystem::path& out_dir) {
  std::error_code ec;
  std::filesystem::create_directories(out_dir, ec);
  if (ec || !std::filesystem::is_directory(out_dir))
    throw ClientError(kExitUsage, "radbake: cannot create --out directory " + out_dir.string() + ": " +
                                      (ec ? ec.message() : "a file of that name is in the way"));
}

// A quoted-string in Content-Disposition: WHATWG's form encoding escapes exactly these.
std::string form_quoted(std::string_view text) {
  std::string quoted;
  for (const char c : text) {
    if (c == '"') quoted += "%22";
    else if (c == '\r') quoted += "%0D";
    else if (c == '\n') quoted += "%0A";
    else quoted += c;
  }
  return quoted;
}

// multipart/form-data with `spec` (JSON), `scene` (the GLB) and, where the job has one, its sky
// map as `environment` (an EXR), docs/api.md "POST /v1/jobs".
std::string multipart_body(const std::string& boundary, const std::string& spec_json, const std::string& scene_bytes,
                           const std::string& scene_file_name, const std::string& environment_bytes) {
  std::string body;
  body.reserve(scene_bytes.size() + environment_bytes.size() + spec_json.size() + 512);
  body += "--" + boundary + "\r\n";
  body += "Content-Disposition: form-data; name=\"spec\"\r\n";
  body += "Content-Type: application/json\r\n\r\n";
  body += spec_json;
  body += "\r\n--" + boundary + "\r\n";
  body += "Content-Disposition: form-data; name=\"scene\"; filename=\"" + form_quoted(scene_file_name) + "\"\r\n";
  body += "Content-Type: model/gltf-binary\r\n\r\n";
  body += scene_bytes;
  if (!environment_bytes.empty()) {
    body += "\r\n--" + boundary + "\r\n";
    body += "Content-Disposition: form-data; name=\"environment\"; filename=\"environment.exr\"\r\n";
    body += "Content-Type: image/x-exr\r\n\r\n";
    body += environment_bytes;
  }
  body += "\r\n--" + boundary + "--\r\n";
  return body;
}

// Result names become file names under --out: a plain name only, whatever the server says.
bool is_plain_file_name(std::string_view name) {
  return !name.empty() && name.front() != '.' && std::all_of(name.begin(), name.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' || c == '_' ||
           c == '-';
  });
}

// Sorted, so the output does not depend on the map's order; the documented five when the
// status lists no links.
// The result files as the daemon lists them in the status (links.results), so the client keeps
// no list of its own.
std::set<std::string> result_names(const v1::JobStatus& status) {
  std::set<std::string> names;
  for (const auto& [name, link] : status.links().results()) names.insert(name);
  return names;
}

const char* state_name(v1::JobStatus::State state) { return v1::JobStatus::State_Name(state).c_str(); }

void print_status(const v1::JobStatus& status) {
  std::printf("%s  %s", status.id().c_str(), state_name(status.state()));
  if (status.partial()) std::printf(" (partial)");
  if (status.attempts() > 1) std::printf("  attempt %d", status.attempts());
  std::printf("\n");
  if (!status.spec().name().empty()) std::printf("  name:      %s\n", status.spec().name().c_str());
  if (!status.daemon().empty()) std::printf("  daemon:    %s\n", status.daemon().c_str());
  if (status.state() == v1::JobStatus::QUEUED && status.queue_position() > 0)
    std::printf("  queue:     position %d\n", status.queue_position());
  std::printf("  progress:  iteration %lld, residual %.3e, elapsed %.1f s", static_cast<long long>(status.iteration()),
              status.residual(), status.elapsed_s());
  if (!wire::is_finished(status.state())) {
    if (status.eta_s() >= 0) std::printf(", ETA %.1f s", status.eta_s());
    else std::printf(", ETA unknown");
  }
  std::printf("\n");
  if (status.texels() > 0) std::printf("  texels:    %lld\n", static_cast<long long>(status.texels()));
  for (const auto& effect : status.effects())  // the bake's effect plan (docs/effects.md)
    std::printf("  effect:    %s %s: %s\n", effect.effect().c_str(), effect.simulated() ? "simulated" : "skipped", effect.reason().c_str());
  std::printf("  created:   %s\n", status.created_at().c_str());
  if (!status.started_at().empty()) std::printf("  started:   %s\n", status.started_at().c_str());
  if (!status.finished_at().empty()) std::printf("  finished:  %s\n", status.finished_at().c_str());
  if (!status.stop_reason().empty()) std::printf("  stopped:   %s\n", status.stop_reason().c_str());
  if (status.has_error())
    std::printf("  error:     %s: %s\n", status.error().code().c_str(), status.error().message().c_str());
  for (const auto& warning : status.warnings()) std::printf("  warning:   %s\n", warning.c_str());
  if (wire::has_results(status)) {
    std::printf("  results:  ");
    for (const auto& name : result_names(status)) std::printf(" %s", name.c_str());
    std::printf("\n");
  }
}

}  // namespace

std::string job_path(std::string_view job_id) { return "/v1/jobs/" + percent_encode(job_id); }

v1::JobStatus parse_status(std::string_view body, const std::string& what) {
  v1::JobStatus status;
  try {
    wire::from_json(body, status, wire::UnknownFields::ignore);
  } catch (const wire::WireError& error) {
    throw ClientError(kExitUnreachable, "radbake: " + what + " did not answer a JobStatus: " + error.what());
  }
  return status;
}

v1::JobStatus get_status(const HttpClient& http, std::string_view job_id) {
  HttpRequest request;
  request.path = job_path(job_id);
  return parse_status(http.send(request).body, "GET " + http.server().http_url(request.path));
}

int exit_code_for(const v1::JobStatus& status) {
  switch (status.state()) {
    case v1::JobStatus::FAILED:
    case v1::JobStatus::CORRUPT: return kExitBakeFailed;
    case v1::JobStatus::CANCELLED: return kExitCancelled;
    case v1::JobStatus::STOPPED: return kExitStopped;
    default: return kExitOk;
  }
}

void fetch_results(const HttpClient& http, const v1::JobStatus& status, const std::filesystem::path& out_dir,
                   std::FILE* paths_out) {
  const auto names = result_names(status);
  if (names.empty())
    throw ClientError(kExitUnreachable, "radbake: job " + status.id() + " has results (" + state_name(status.state()) +
                                            ") but its status links none; is the daemon older than this client?");
  for (const auto& name : names)
    if (!is_plain_file_name(name))
      throw ClientError(kExitUnreachable, "radbake: job " + status.id() + " lists a result named '" + name +
                                              "', which is not a plain file name; not writing it");

  create_out_dir(out_dir);
  for (const auto& name : names) {
    const auto final_path = out_dir / name;
    // Hidden and renamed when complete, so DIR/name is either the whole result or absent.
    const auto partial_path = out_dir / ("." + name + ".tmp");
    try {
      http.download(job_path(status.id()) + "/result/" + percent_encode(name), partial_path);
    } catch (...) {
      std::error_code ignored;
      std::filesystem::remove(partial_path, ignored);
      throw;
    }
    std::error_code ec;
    std::filesystem::rename(partial_path, final_path, ec);
    if (ec) {
      std::filesystem::remove(partial_path, ec);
      throw ClientError(kExitUsage, "radbake: cannot write " + final_path.string() + ": " + ec.message());
    }
    std::fprintf(paths_out, "%s\n", final_path.string().c_str());
    std::fflush(paths_out);
  }
}

int pack_command(const std::filesystem::path& scene, const std::filesystem::path& out) {
  const std::string text = read_file(scene, "scene");
  if (!is_gltf_json({reinterpret_cast<const std::uint8_t*>(text.data()), text.size()}))
    throw ClientError(kExitUsage, "radbake: " + scene.string() + " is not glTF JSON (a .gltf); a GLB needs no packing");
  const std::vector<std::uint8_t> packed = pack_scene(scene, text);
  // Whole or not at all: a half-written GLB left behind would fail later, far from here.
  const std::filesystem::path partial = out.string() + ".partial";
  {
    std::ofstream file(partial, std::ios::binary | std::ios::trunc);
    if (!file.write(reinterpret_cast<const char*>(packed.data()), static_cast<std::streamsize>(packed.size())) || !file.flush()) {
      std::error_code ec;
      std::filesystem::remove(partial, ec);
      throw ClientError(kExitUsage, "radbake: cannot write " + out.string() + ": " + std::generic_category().message(errno));
    }
  }
  std::error_code ec;
  std::filesystem::rename(partial, out, ec);
  if (ec) throw ClientError(kExitUsage, "radbake: cannot write " + out.string() + ": " + ec.message());
  std::printf("%s: %zu bytes\n", out.string().c_str(), packed.size());
  return kExitOk;
}

int submit_command(const HttpClient& http, const SubmitOptions& options) {
  v1::JobSpec spec;
  for (const auto& item : options.settings) {
    const auto equals = item.find('=');
    if (equals == std::string::npos || equals == 0)
      throw ClientError(kExitUsage, "radbake: --set '" + item + "' is not key=value");
    (*spec.mutable_settings())[item.substr(0, equals)] = item.substr(equals + 1);
  }
  spec.set_priority(options.priority);
  spec.set_name(options.name.value_or(options.scene.filename().string()));

  std::string scene_bytes = read_file(options.scene, "scene");
  std::string upload_name = options.scene.filename().string();
  // The daemon takes one file: a .gltf goes up as a GLB with the files beside it inside.
  if (is_gltf_json({reinterpret_cast<const std::uint8_t*>(scene_bytes.data()), scene_bytes.size()})) {
    const std::vector<std::uint8_t> packed = pack_scene(options.scene, scene_bytes);
    scene_bytes.assign(packed.begin(), packed.end());
    upload_name = std::filesystem::path(upload_name).replace_extension(".glb").string();
  }
  // environment.map names a file here, on the client's machine: it goes up with the scene, as
  // the daemon cannot read this machine's files.
  std::string environment_bytes;
  if (auto it = spec.mutable_settings()->find("environment.map"); it != spec.mutable_settings()->end()) {
    environment_bytes = read_file(it->second, "environment.map");
    spec.mutable_settings()->erase(it);
  }
  // Before the upload, so that a bad --out does not cost a bake.
  if (!options.out_dir.empty()) create_out_dir(options.out_dir);

  std::string boundary;
  do boundary = "radbake-" + random_hex(32);
  while (scene_bytes.find(boundary) != std::string::npos || environment_bytes.find(boundary) != std::string::npos);

  HttpRequest request;
  request.method = http::verb::post;
  request.path = "/v1/jobs";
  request.content_type = "multipart/form-data; boundary=" + boundary;
  request.body = multipart_body(boundary, wire::to_json(spec), scene_bytes, upload_name, environment_bytes);
  // The same key on every retry of this submission: a retry after a lost answer gets the job
  // the first attempt created instead of a second bake.
  request.headers.emplace_back("Idempotency-Key", random_hex(32));

  const auto submitted = parse_status(http.send(request).body, "POST " + http.server().http_url(request.path));
  if (options.json) std::printf("%s\n", wire::to_json(submitted).c_str());
  else std::printf("%s\n", submitted.id().c_str());
  std::fflush(stdout);

  if (!options.wait && options.out_dir.empty()) return kExitOk;
  const auto final_status = watch_job(http, submitted.id(), options.json);
  if (!options.out_dir.empty()) {
    if (wire::has_results(final_status))
      // With --json, stdout holds JSON lines only.
      fetch_results(http, final_status, options.out_dir, options.json ? stderr : stdout);
    else
      std::fprintf(stderr, "radbake: job %s is %s with no results; nothing written to %s\n", final_status.id().c_str(),
                   state_name(final_status.state()), options.out_dir.string().c_str());
  }
  return exit_code_for(final_status);
}

int watch_command(const HttpClient& http, const std::string& job_id, bool json) {
  return exit_code_for(watch_job(http, job_id, json));
}

int status_command(const HttpClient& http, const std::string& job_id, bool json) {
  const auto status = get_status(http, job_id);
  if (json) std::printf("%s\n", wire::to_json(status).c_str());
  else print_status(status);
  return kExitOk;
}

int fetch_command(const HttpClient& http, const std::string& job_id, const std::filesystem::path& out_dir) {
  const auto status = get_status(http, job_id);
  if (!wire::has_results(status)) {
    std::string why = "job " + status.id() + " has no results: it is " + state_name(status.state());
    if (status.state() == v1::JobStatus::CANCELLED) why += " before any result was kept";
    if (status.has_error()) why += " (" + status.error().code() + ": " + status.error().message() + ")";
    throw ClientError(kExitRefused, "radbake: " + why);
  }
  fetch_results(http, status, out_dir, stdout);
  return kExitOk;
}

int cancel_command(const HttpClient& http, const std::string& job_id) {
  HttpRequest request;
  request.method = http::verb::delete_;
  request.path = job_path(job_id);
  const auto status = parse_status(http.send(request).body, "DELETE " + http.server().http_url(request.path));
  std::printf("%s %s%s\n", status.id().c_str(), state_name(status.state()),
              wire::is_finished(status.state()) ? "" : " (stops after its current iteration)");
  return kExitOk;
}

int list_command(const HttpClient& http, const std::string& state_filter, bool json) {
  std::string base_path = "/v1/jobs?page_size=100";
  if (!state_filter.empty()) base_path += "&state=" + percent_encode(state_filter);

  std::vector<v1::JobStatus> jobs;
  std::string page_token;
  do {
    HttpRequest request;
    request.path = base_path + (page_token.empty() ? "" : "&page_token=" + percent_encode(page_token));
    const std::string what = "GET " + http.server().http_url(request.path);
    v1::JobList page;
    try {
      wire::from_json(http.send(request).body, page, wire::UnknownFields::ignore);
    } catch (const wire::WireError& error) {
      throw ClientError(kExitUnreachable, "radbake: " + what + " did not answer a JobList: " + error.what());
    }
    if (!page.next_page_token().empty() && page.next_page_token() == page_token)
      throw ClientError(kExitUnreachable, "radbake: " + what + " answered its own page token again");
    page_token = page.next_page_token();
    for (auto& job : *page.mutable_jobs()) {
      // JSON lines go out page by page; the table needs every row for its widths.
      if (json) std::printf("%s\n", wire::to_json(job).c_str());
      else jobs.push_back(std::move(job));
    }
  } while (!page_token.empty());
  if (json) return kExitOk;

  int id_width = 2;
  for (const auto& job : jobs) id_width = std::max(id_width, static_cast<int>(job.id().size()));
  std::printf("%-*s  %-9s  %9s  %9s  %9s  %s\n", id_width, "ID", "STATE", "ITERATION", "RESIDUAL", "ELAPSED", "NAME");
  for (const auto& job : jobs)
    std::printf("%-*s  %-9s  %9lld  %9.3e  %7.1f s  %s\n", id_width, job.id().c_str(), state_name(job.state()),
                static_cast<long long>(job.iteration()), job.residual(), job.elapsed_s(), job.spec().name().c_str());
  return kExitOk;
}

}  // namespace radbake::client
