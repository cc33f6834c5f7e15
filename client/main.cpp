// radbake: the thin command-line client of the radbake daemon (docs/api.md, "The client").
// It speaks the job API over HTTP and WebSocket; it links the wire schema, never the engine.
#include <cstdio>
#include <cstdlib>
#include <string>

#include <CLI/CLI.hpp>

#include "client_error.h"
#include "commands.h"
#include "server_url.h"
#include "wire.h"

namespace {

using namespace radbake::client;

constexpr const char* kDefaultServer = "http://127.0.0.1:8765";

struct Credentials {
  std::string token_file, ca_file;
};

void add_server_option(CLI::App* command, std::string& server, Credentials& credentials) {
  command->add_option("--server", server, "Daemon URL, http[s]://HOST:PORT[/prefix]")
      ->type_name("URL")
      ->envname("RADBAKE_SERVER")
      ->default_str(kDefaultServer);
  command->add_option("--token-file", credentials.token_file, "The daemon's API token, the file's first line (default: $RADBAKE_TOKEN)")
      ->type_name("FILE");
  command->add_option("--ca-file", credentials.ca_file, "https: PEM certificates to trust for the daemon (default: the system's)")
      ->type_name("FILE")
      ->envname("RADBAKE_CA_FILE");
}

int run(int argc, char** argv) {
  CLI::App app{"radbake: submit scenes to a radbake daemon, watch their bakes and fetch the lightmaps.\n"
               "Exit status: 0 converged (or the request succeeded), 1 bad usage or local error, 2 the bake "
               "failed,\n3 cancelled, 4 stopped on a budget, 5 server unreachable or still refusing, "
               "6 request refused (4xx)."};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string("radbake ") + RADBAKE_VERSION);

  std::string server = kDefaultServer;
  Credentials credentials;
  std::string job_id;
  bool json = false;

  SubmitOptions submit;
  std::string scene, out_dir, name;
  auto* submit_command_line = app.add_subcommand("submit", "Upload a scene as a new bake job and print its id");
  submit_command_line->add_option("SCENE", scene, "The scene: a .glb, or a .gltf (packed with the files beside it)")->required();
  add_server_option(submit_command_line, server, credentials);
  submit_command_line->add_option("--set", submit.settings, "A bake setting key=value (docs/settings.md); repeatable")
      ->type_name("KEY=VALUE")
      ->allow_extra_args(false);
  submit_command_line->add_option("--priority", submit.priority, "Higher runs first, -100..100")->default_val(0);
  submit_command_line->add_option("--name", name, "Shown in listings (default: the scene's file name)")
      ->type_name("TEXT");
  submit_command_line->add_flag("--wait", submit.wait, "Watch the bake to its end; exit with its result");
  submit_command_line->add_option("--out", out_dir, "Then fetch every result into DIR (implies --wait)")
      ->type_name("DIR");
  submit_command_line->add_flag("--json", json, "Print the JobStatus (and with --wait every event) as JSON lines");

  auto* watch_command_line = app.add_subcommand("watch", "Follow a job's progress to its end; exit with its result");
  watch_command_line->add_option("ID", job_id, "Job id")->required();
  add_server_option(watch_command_line, server, credentials);
  watch_command_line->add_flag("--json", json, "Print every event as one JSON line on stdout");

  auto* status_command_line = app.add_subcommand("status", "Show a job's status");
  status_command_line->add_option("ID", job_id, "Job id")->required();
  add_server_option(status_command_line, server, credentials);
  status_command_line->add_flag("--json", json, "Print the JobStatus as JSON");

  auto* fetch_command_line = app.add_subcommand("fetch", "Download a finished job's results into DIR");
  fetch_command_line->add_option("ID", job_id, "Job id")->required();
  fetch_command_line->add_option("--out", out_dir, "Directory for the results (created when missing)")
      ->type_name("DIR")
      ->required();
  add_server_option(fetch_command_line, server, credentials);

  auto* cancel_command_line = app.add_subcommand("cancel", "Cancel a job (a running bake keeps what it has)");
  cancel_command_line->add_option("ID", job_id, "Job id")->required();
  add_server_option(cancel_command_line, server, credentials);

  std::string state_filter;
  auto* list_command_line = app.add_subcommand("list", "List jobs, newest first");
  list_command_line->add_option("--state", state_filter, "Only jobs in this state (QUEUED, RUNNING, CONVERGED, ...)")
      ->type_name("STATE");
  add_server_option(list_command_line, server, credentials);
  list_command_line->add_flag("--json", json, "Print one JobStatus per line as JSON");

  std::string pack_out;
  auto* pack_command_line = app.add_subcommand("pack", "Pack a .gltf and the buffers and images beside it into one GLB");
  pack_command_line->add_option("SCENE", scene, "The .gltf")->required();
  pack_command_line->add_option("OUT", pack_out, "The GLB to write")->required();

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& error) {
    // Help and version are 0; every usage error is 1 (docs/api.md), whatever CLI11 numbers it.
    return app.exit(error) == 0 ? kExitOk : kExitUsage;
  }

  if (pack_command_line->parsed()) return pack_command(scene, pack_out);
  ServerUrl server_url = parse_server_url(server);
  server_url.bearer_token = read_bearer_token(credentials.token_file);
  server_url.ca_file = credentials.ca_file;
  const HttpClient http(std::move(server_url));
  if (submit_command_line->parsed()) {
    submit.scene = scene;
    submit.out_dir = out_dir;
    submit.json = json;
    if (!name.empty()) submit.name = name;
    return submit_command(http, submit);
  }
  if (list_command_line->parsed()) return list_command(http, state_filter, json);
  if (job_id.empty()) throw ClientError(kExitUsage, "radbake: the job id is empty");
  if (watch_command_line->parsed()) return watch_command(http, job_id, json);
  if (status_command_line->parsed()) return status_command(http, job_id, json);
  if (fetch_command_line->parsed()) return fetch_command(http, job_id, out_dir);
  if (cancel_command_line->parsed()) return cancel_command(http, job_id);
  return kExitUsage;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const ClientError& error) {
    std::fprintf(stderr, "%s\n", error.what());
    return error.exit_code();
  } catch (const std::exception& error) {
    std::fprintf(stderr, "radbake: %s\n", error.what());
    return kExitUsage;
  }
}
