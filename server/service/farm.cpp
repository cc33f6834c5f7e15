#include "farm.h"

#include <nats/nats.h>

#include <algorithm>
#include <cstring>
#include <iostream>
#include <random>
#include <sstream>

#include "sha256.h"
#include "wire.h"

namespace radbake::service {
namespace {

using namespace std::chrono_literals;

constexpr const char* kStream = "RADBAKE_QUEUE";
constexpr const char* kQueueSubject = "radbake.queue.jobs";
constexpr const char* kConsumer = "radbake-bakers";
constexpr const char* kJobsBucket = "radbake_jobs";
constexpr const char* kKeysBucket = "radbake_keys";
constexpr const char* kBlobsBucket = "radbake_blobs";
// Under the server's default max_payload of 1 MiB, with room for the headers.
constexpr std::size_t kChunkBytes = 768 * 1024;

std::string last_error(natsStatus status) {
  natsStatus ignored = NATS_OK;
  const char* text = nats_GetLastError(&ignored);
  std::string out = natsStatus_GetText(status);
  if (text && *text && std::strstr(text, out.c_str()) == nullptr) out += std::string(": ") + text;
  else if (text && *text) out = text;
  return out;
}

// A failure that a NATS server coming back would mend (as opposed to a refusal).
bool transient(natsStatus status) {
  switch (status) {
    case NATS_TIMEOUT:
    case NATS_CONNECTION_CLOSED:
    case NATS_CONNECTION_DISCONNECTED:
    case NATS_NO_SERVER:
    case NATS_NO_RESPONDERS:
    case NATS_STALE_CONNECTION:
    case NATS_IO_ERROR:
    case NATS_NOT_YET_CONNECTED:
      return true;
    default:
      return false;
  }
}

bool wrong_last_sequence(natsStatus status) {
  if (status != NATS_ERR) return false;
  natsStatus ignored = NATS_OK;
  const char* text = nats_GetLastError(&ignored);
  return text && std::strstr(text, "wrong last sequence") != nullptr;
}

std::string random_hex(int digits) {
  static std::mutex mutex;
  static std::mt19937_64 random{std::random_device{}()};
  std::lock_guard lock(mutex);
  static const char* hex = "0123456789abcdef";
  std::string out;
  for (int i = 0; i < digits; ++i) out += hex[random() & 15];
  return out;
}

// KV keys allow [-/_=.a-zA-Z0-9]; an idempotency key may hold more (':'), so it is hashed.
std::string key_name(const std::string& key) { return "k" + sha256_hex(key); }

// A blob's manifest (Farm::put_blob): "<generation> <size> <chunks> <sha256>".
struct Manifest {
  std::string generation, digest;
  std::size_t size = 0, chunks = 0;
  std::string chunk_key(const std::string& name, std::size_t i) const { return name + "." + generation + "." + std::to_string(i); }
};

std::optional<Manifest> parse_manifest(kvEntry* entry) {
  std::istringstream in(std::string(static_cast<const char*>(kvEntry_Value(entry)), static_cast<std::size_t>(kvEntry_ValueLen(entry))));
  Manifest manifest;
  if (!(in >> manifest.generation >> manifest.size >> manifest.chunks >> manifest.digest)) return std::nullopt;
  return manifest;
}

// The manifest now under `name`, or nullopt (none, or unreadable); no retries.
std::optional<Manifest> current_manifest(kvStore* blobs, const std::string& name) {
  kvEntry* entry = nullptr;
  if (kvStore_Get(&entry, blobs, name.c_str()) != NATS_OK) return std::nullopt;
  std::optional<Manifest> manifest = parse_manifest(entry);
  kvEntry_Destroy(entry);
  return manifest;
}

void delete_chunks(kvStore* blobs, const std::string& name, const Manifest& manifest) {
  for (std::size_t i = 0; i < manifest.chunks; ++i) kvStore_Delete(blobs, manifest.chunk_key(name, i).c_str());
}

}  // namespace

struct Farm::Impl {
  natsConnection* connection = nullptr;
  jsCtx* js = nullptr;
  natsSubscription* queue = nullptr;  // the pull subscription of radbake-bakers
  std::mutex queue_mutex;             // one fetch at a time on it
  kvStore* jobs = nullptr;
  kvStore* keys = nullptr;
  kvStore* blobs = nullptr;
  std::vector<natsSubscription*> subscriptions;
  std::atomic<bool> closing{false};
  std::thread watcher;
  kvWatcher* records_watcher = nullptr;  // the watcher thread's; destroyed with the connection closed
  std::function<void(const std::string&, const std::string&, std::string)> event_handler;
  std::function<void(const std::string&)> cancel_handler;

  ~Impl() {
    closing = true;
    if (watcher.joinable()) watcher.join();
    // Drained, so no handler is still running on a libnats thread when the farm goes.
    for (natsSubscription* s : subscriptions) {
      if (natsSubscription_Drain(s) == NATS_OK) natsSubscription_WaitForDrainCompletion(s, 2000);
      natsSubscription_Destroy(s);
    }
    if (queue) natsSubscription_Destroy(queue);
    if (jobs) kvStore_Destroy(jobs);
    if (keys) kvStore_Destroy(keys);
    if (blobs) kvStore_Destroy(blobs);
    if (js) jsCtx_Destroy(js);
    if (connection) natsConnection_Close(connection);
    // With the connection closed its unsubscription fails before it would delete the consumer,
    // so no mending thread of libnats can race it (watch_records); the server forgets the
    // consumer once nobody listens.
    if (records_watcher) kvWatcher_Destroy(records_watcher);
    if (connection) natsConnection_Destroy(connection);
  }
};

namespace {

// Runs `step` until it returns something other than a transient failure, for up to `budget`:
// a NATS server restarting makes the daemon wait, not lose what it was writing.
template <typename Step>
natsStatus with_retries(const FarmOptions& options, const std::atomic<bool>& closing, const char* what, Step&& step) {
  const auto deadline = std::chrono::steady_clock::now() + options.outage_budget;
  auto delay = 100ms;
  bool said = false;
  while (true) {
    const natsStatus status = step();
    if (!transient(status) || closing || std::chrono::steady_clock::now() >= deadline) return status;
    if (!said) {
      std::cerr << "warning: farm: " << what << ": " << last_error(status) << "; retrying for up to " << options.outage_budget.count()
                << " s" << std::endl;
      said = true;
    }
    std::this_thread::sleep_for(delay);
    delay = std::min(delay * 2, std::chrono::milliseconds(2000));
  }
}

void check(natsStatus status, const std::string& what) {
  if (status != NATS_OK) throw FarmError("farm: " + what + ": " + last_error(status));
}

kvStore* bucket(jsCtx* js, const char* name, const char* description, std::uint8_t history) {
  kvStore* kv = nullptr;
  if (js_KeyValue(&kv, js, name) == NATS_OK) return kv;
  kvConfig config;
  kvConfig_Init(&config);
  config.Bucket = name;
  config.Description = description;
  config.History = history;
  config.StorageType = js_FileStorage;
  check(js_CreateKeyValue(&kv, js, &config), std::string("creating KV bucket ") + name);
  return kv;
}

}  // namespace

Farm::Farm(FarmOptions options) : options_(std::move(options)), impl_(std::make_unique<Impl>()) {
  natsOptions* nats_options = nullptr;
  check(natsOptions_Create(&nats_options), "options");
  std::unique_ptr<natsOptions, void (*)(natsOptions*)> owned(nats_options, natsOptions_Destroy);
  check(natsOptions_SetURL(nats_options, options_.url.c_str()), "--queue " + options_.url);
  natsOptions_SetName(nats_options, ("radbake " + options_.daemon_name).c_str());
  // Reconnect for ever: the daemon keeps serving what it knows while NATS is away.
  natsOptions_SetMaxReconnect(nats_options, -1);
  natsOptions_SetReconnectWait(nats_options, 250);
  natsOptions_SetTimeout(nats_options, 5000);
  const natsStatus connected = natsConnection_Connect(&impl_->connection, nats_options);
  if (connected != NATS_OK)
    throw FarmError("--queue " + options_.url + ": cannot reach NATS (" + last_error(connected) + "); is nats-server running with -js?");
  check(natsConnection_JetStream(&impl_->js, impl_->connection, nullptr), "JetStream context");

  jsStreamInfo* stream_info = nullptr;
  jsErrCode js_error = static_cast<jsErrCode>(0);
  if (const natsStatus found = js_GetStreamInfo(&stream_info, impl_->js, kStream, nullptr, &js_error); found != NATS_OK) {
    // Without JetStream nobody answers its API subjects.
    if (found == NATS_NO_RESPONDERS || js_error == JSNotEnabledErr || js_error == JSNotEnabledForAccountErr)
      throw FarmError("--queue " + options_.url + ": the NATS server has no JetStream (start it with -js)");
    jsStreamConfig config;
    jsStreamConfig_Init(&config);
    config.Name = kStream;
    config.Description = "radbake: jobs waiting for a daemon with a free GPU context";
    const char* subjects[] = {kQueueSubject};
    config.Subjects = subjects;
    config.SubjectsLen = 1;
    config.Retention = js_WorkQueuePolicy;
    config.Storage = js_FileStorage;
    const natsStatus added = js_AddStream(&stream_info, impl_->js, &config, nullptr, &js_error);
    if (added != NATS_OK) {
      if (js_error == JSNotEnabledErr || js_error == JSNotEnabledForAccountErr)
        throw FarmError("--queue " + options_.url + ": the NATS server has no JetStream (start it with -js)");
      check(added, std::string("creating stream ") + kStream);
    }
  }
  jsStreamInfo_Destroy(stream_info);

  jsConsumerConfig consumer;
  jsConsumerConfig_Init(&consumer);
  consumer.Durable = kConsumer;
  consumer.Description = "radbake daemons pulling jobs to bake";
  consumer.AckPolicy = js_AckExplicit;
  consumer.AckWait = std::chrono::nanoseconds(options_.ack_wait).count();
  // One delivery more than the attempts: the daemon that gets it ends the job FAILED and terms it.
  consumer.MaxDeliver = options_.max_attempts + 1;
  consumer.MaxAckPending = -1;
  consumer.FilterSubject = kQueueSubject;
  jsSubOptions sub_options;
  jsSubOptions_Init(&sub_options);
  sub_options.Stream = kStream;
  sub_options.Consumer = nullptr;
  sub_options.Config = consumer;
  if (js_PullSubscribe(&impl_->queue, impl_->js, kQueueSubject, kConsumer, nullptr, &sub_options, &js_error) != NATS_OK) {
    // The consumer exists with other values (a farm whose daemons were started with different
    // --max-attempts or --farm-ack-wait): bind to it as it is, and say which values rule.
    const std::string why = last_error(NATS_ERR);
    jsSubOptions_Init(&sub_options);
    sub_options.Stream = kStream;
    sub_options.Consumer = kConsumer;
    check(js_PullSubscribe(&impl_->queue, impl_->js, kQueueSubject, kConsumer, nullptr, &sub_options, &js_error),
          std::string("pull subscription ") + kConsumer);
    std::cerr << "warning: farm: the consumer " << kConsumer << " keeps the AckWait and MaxDeliver it was made with, not this daemon's ("
              << why << ")" << std::endl;
  }

  // The heartbeats follow the consumer's AckWait, whoever made it.
  jsConsumerInfo* consumer_info = nullptr;
  if (js_GetConsumerInfo(&consumer_info, impl_->js, kStream, kConsumer, nullptr, &js_error) == NATS_OK) {
    if (consumer_info->Config && consumer_info->Config->AckWait > 0)
      options_.ack_wait = std::chrono::duration_cast<std::chrono::seconds>(std::chrono::nanoseconds(consumer_info->Config->AckWait));
    jsConsumerInfo_Destroy(consumer_info);
  }
  impl_->jobs = bucket(impl_->js, kJobsBucket, "radbake: every job's spec and status", 1);
  impl_->keys = bucket(impl_->js, kKeysBucket, "radbake: idempotency keys -> job ids", 1);
  impl_->blobs = bucket(impl_->js, kBlobsBucket, "radbake: scenes, checkpoints and results, chunked", 1);
}

Farm::~Farm() = default;

// ---------------------------------------------------------------------------------------------
FarmDelivery::FarmDelivery(void* message, std::string job_id, std::uint64_t sequence, std::uint64_t delivered)
    : message_(message), job_id_(std::move(job_id)), sequence_(sequence), delivered_(delivered) {}

FarmDelivery::~FarmDelivery() { natsMsg_Destroy(static_cast<natsMsg*>(message_)); }

void FarmDelivery::in_progress() { natsMsg_InProgress(static_cast<natsMsg*>(message_), nullptr); }

void FarmDelivery::ack() {
  // AckSync: the server has it when this returns, so a job is not baked twice after a restart.
  natsStatus status = NATS_OK;
  for (int i = 0; i < 40; ++i) {
    status = natsMsg_AckSync(static_cast<natsMsg*>(message_), nullptr, nullptr);
    if (status == NATS_OK || !transient(status)) break;
    std::this_thread::sleep_for(500ms);
  }
  if (status != NATS_OK)
    std::cerr << "warning: farm: ack of job " << job_id_ << " failed (" << last_error(status)
              << "); it comes back after AckWait and is found finished" << std::endl;
}

void FarmDelivery::term() {
  if (const natsStatus status = natsMsg_Term(static_cast<natsMsg*>(message_), nullptr); status != NATS_OK)
    std::cerr << "warning: farm: term of job " << job_id_ << " failed: " << last_error(status) << std::endl;
}

// ---------------------------------------------------------------------------------------------
void Farm::enqueue(const std::string& job_id, const std::string& message_id) {
  jsPubAck* ack = nullptr;
  jsErrCode js_error = static_cast<jsErrCode>(0);
  jsPubOptions publish;
  jsPubOptions_Init(&publish);
  publish.MsgId = message_id.c_str();
  const natsStatus status = with_retries(options_, impl_->closing, "queueing a job", [&] {
    return js_Publish(&ack, impl_->js, kQueueSubject, job_id.data(), static_cast<int>(job_id.size()), &publish, &js_error);
  });
  jsPubAck_Destroy(ack);
  check(status, "queueing job " + job_id);
}

std::unique_ptr<FarmDelivery> Farm::next(std::chrono::milliseconds wait) {
  std::lock_guard lock(impl_->queue_mutex);
  natsMsgList list{};
  jsErrCode js_error = static_cast<jsErrCode>(0);
  const natsStatus status = natsSubscription_Fetch(&list, impl_->queue, 1, wait.count(), &js_error);
  if (status != NATS_OK) {
    natsMsgList_Destroy(&list);
    if (status != NATS_TIMEOUT) std::this_thread::sleep_for(std::min(wait, std::chrono::milliseconds(500)));  // NATS away: do not spin
    return nullptr;
  }
  std::unique_ptr<FarmDelivery> delivery;
  for (int i = 0; i < list.Count; ++i) {
    natsMsg* message = list.Msgs[i];
    list.Msgs[i] = nullptr;
    jsMsgMetaData* meta = nullptr;
    if (natsMsg_GetMetaData(&meta, message) != NATS_OK) {
      natsMsg_Destroy(message);
      continue;
    }
    std::string id(natsMsg_GetData(message), static_cast<std::size_t>(natsMsg_GetDataLength(message)));
    delivery = std::make_unique<FarmDelivery>(message, std::move(id), meta->Sequence.Stream, meta->NumDelivered);
    jsMsgMetaData_Destroy(meta);
  }
  natsMsgList_Destroy(&list);
  return delivery;
}

// ---------------------------------------------------------------------------------------------
std::optional<Farm::Versioned> Farm::record(const std::string& job_id) {
  kvEntry* entry = nullptr;
  const natsStatus status = with_retries(options_, impl_->closing, "reading a job record", [&] { return kvStore_Get(&entry, impl_->jobs, job_id.c_str()); });
  if (status == NATS_NOT_FOUND) return std::nullopt;
  check(status, "reading the record of job " + job_id);
  Versioned out;
  out.revision = kvEntry_Revision(entry);
  const std::string json(static_cast<const char*>(kvEntry_Value(entry)), static_cast<std::size_t>(kvEntry_ValueLen(entry)));
  kvEntry_Destroy(entry);
  try {
    wire::from_json(json, out.record, wire::UnknownFields::ignore);
  } catch (const std::exception& e) {
    throw FarmError("farm: the record of job " + job_id + " does not parse: " + e.what());
  }
  return out;
}

void Farm::create_record(const v1::FarmRecord& record) {
  const std::string json = wire::to_json(record);
  std::uint64_t revision = 0;
  const natsStatus status = with_retries(options_, impl_->closing, "creating a job record", [&] {
    return kvStore_Create(&revision, impl_->jobs, record.job().id().c_str(), json.data(), static_cast<int>(json.size()));
  });
  check(status, "creating the record of job " + record.job().id());
}

std::optional<std::uint64_t> Farm::update_record(const v1::FarmRecord& record, std::uint64_t revision) {
  const std::string json = wire::to_json(record);
  std::uint64_t written = 0;
  const natsStatus status = with_retries(options_, impl_->closing, "writing a job record", [&] {
    return kvStore_Update(&written, impl_->jobs, record.job().id().c_str(), json.data(), static_cast<int>(json.size()), revision);
  });
  if (wrong_last_sequence(status)) return std::nullopt;
  check(status, "writing the record of job " + record.job().id());
  return written;
}

void Farm::watch_records(std::function<void(const v1::FarmRecord&, std::uint64_t)> on_change) {
  impl_->watcher = std::thread([this, on_change = std::move(on_change)] {
    Impl& impl = *impl_;
    // A watcher is an ordered consumer, and libnats mends it on its own: after a reconnection,
    // a gap or missed heartbeats it makes the consumer anew from the next record, on a thread of
    // its own. So a watcher is never destroyed while the connection is up: destroying deletes
    // the consumer by a name that the mending thread frees and replaces meanwhile (libnats 3.4,
    // jsSub_deleteConsumer: ASan caught the use after free when a reconnection and the
    // destruction met). Only a watcher that libnats itself ended (its subscription closed) is
    // made again; the last one is destroyed after the connection closes (~Impl).
    bool said = false;
    while (!impl.closing) {
      if (impl.records_watcher == nullptr && kvStore_WatchAll(&impl.records_watcher, impl.jobs, nullptr) != NATS_OK) {
        impl.records_watcher = nullptr;
        std::this_thread::sleep_for(500ms);
        continue;
      }
      kvEntry* entry = nullptr;
      const natsStatus status = kvWatcher_Next(&entry, impl.records_watcher, 250);
      if (status == NATS_TIMEOUT) continue;
      if (status == NATS_INVALID_SUBSCRIPTION || status == NATS_ILLEGAL_STATE) {
        // Ended: nothing is left to mend it, so no thread can race its destruction.
        kvWatcher_Destroy(impl.records_watcher);
        impl.records_watcher = nullptr;
        continue;
      }
      if (status != NATS_OK) {
        // Dropped messages (a slow consumer) or a connection away: libnats resumes the
        // consumer from the last record it delivered.
        if (!said) std::cerr << "warning: farm: watching the job records: " << last_error(status) << "; resuming" << std::endl;
        said = true;
        std::this_thread::sleep_for(100ms);
        continue;
      }
      said = false;
      if (entry == nullptr) continue;  // the end of the initial values
      if (kvEntry_Operation(entry) == kvOp_Put) {
        v1::FarmRecord record;
        try {
          wire::from_json(std::string_view(static_cast<const char*>(kvEntry_Value(entry)), static_cast<std::size_t>(kvEntry_ValueLen(entry))),
                          record, wire::UnknownFields::ignore);
          on_change(record, kvEntry_Revision(entry));
        } catch (const std::exception& e) {
          std::cerr << "warning: farm: record " << kvEntry_Key(entry) << " skipped: " << e.what() << std::endl;
        }
      }
      kvEntry_Destroy(entry);
    }
  });
}

// ---------------------------------------------------------------------------------------------
std::string Farm::claim_key(const std::string& key, const std::string& job_id) {
  const std::string name = key_name(key);
  while (true) {
    std::uint64_t revision = 0;
    const natsStatus created = with_retries(options_, impl_->closing, "claiming an idempotency key", [&] {
      return kvStore_Create(&revision, impl_->keys, name.c_str(), job_id.data(), static_cast<int>(job_id.size()));
    });
    if (created == NATS_OK) return job_id;
    if (!wrong_last_sequence(created)) check(created, "claiming an idempotency key");
    kvEntry* entry = nullptr;
    const natsStatus got = with_retries(options_, impl_->closing, "reading an idempotency key", [&] { return kvStore_Get(&entry, impl_->keys, name.c_str()); });
    if (got == NATS_NOT_FOUND) continue;  // deleted meanwhile: try again
    check(got, "reading an idempotency key");
    std::string holder(static_cast<const char*>(kvEntry_Value(entry)), static_cast<std::size_t>(kvEntry_ValueLen(entry)));
    kvEntry_Destroy(entry);
    return holder;
  }
}

void Farm::replace_key(const std::string& key, const std::string& job_id) {
  const std::string name = key_name(key);
  std::uint64_t revision = 0;
  check(with_retries(options_, impl_->closing, "replacing an idempotency key",
                     [&] { return kvStore_Put(&revision, impl_->keys, name.c_str(), job_id.data(), static_cast<int>(job_id.size())); }),
        "replacing an idempotency key");
}

// ---------------------------------------------------------------------------------------------
// A blob is its chunks "<name>.<generation>.<i>" and then its manifest "<name>" = "<generation>
// <size> <chunks> <sha256>": a reader that finds a manifest finds all its chunks, and one written
// again (a checkpoint) never mixes with the chunks of the one before.
void Farm::put_blob(const std::string& name, std::string_view bytes) {
  Manifest written{.generation = random_hex(12), .digest = sha256_hex(bytes), .size = bytes.size(),
                   .chunks = std::max<std::size_t>(1, (bytes.size() + kChunkBytes - 1) / kChunkBytes)};
  std::uint64_t revision = 0;
  for (std::size_t i = 0; i < written.chunks; ++i) {
    const std::string key = written.chunk_key(name, i);
    const std::string_view part = bytes.substr(std::min(bytes.size(), i * kChunkBytes), kChunkBytes);
    check(with_retries(options_, impl_->closing, "writing a blob",
                       [&] { return kvStore_Put(&revision, impl_->blobs, key.c_str(), part.data(), static_cast<int>(part.size())); }),
          "writing " + key);
  }
  const std::optional<Manifest> replaced = current_manifest(impl_->blobs, name);
  const std::string manifest = written.generation + " " + std::to_string(written.size) + " " + std::to_string(written.chunks) + " " + written.digest;
  check(with_retries(options_, impl_->closing, "writing a blob",
                     [&] { return kvStore_Put(&revision, impl_->blobs, name.c_str(), manifest.data(), static_cast<int>(manifest.size())); }),
        "writing " + name);
  if (replaced) delete_chunks(impl_->blobs, name, *replaced);
}

std::optional<std::string> Farm::get_blob(const std::string& name) {
  kvEntry* entry = nullptr;
  natsStatus status = with_retries(options_, impl_->closing, "reading a blob", [&] { return kvStore_Get(&entry, impl_->blobs, name.c_str()); });
  if (status == NATS_NOT_FOUND) return std::nullopt;
  check(status, "reading " + name);
  const std::optional<Manifest> manifest = parse_manifest(entry);
  kvEntry_Destroy(entry);
  if (!manifest) throw FarmError("farm: blob " + name + ": its manifest does not parse");
  std::string bytes;
  bytes.reserve(manifest->size);
  for (std::size_t i = 0; i < manifest->chunks; ++i) {
    const std::string key = manifest->chunk_key(name, i);
    status = with_retries(options_, impl_->closing, "reading a blob", [&] { return kvStore_Get(&entry, impl_->blobs, key.c_str()); });
    // Replaced meanwhile (a newer checkpoint): read the newer one.
    if (status == NATS_NOT_FOUND) return get_blob(name);
    check(status, "reading " + key);
    bytes.append(static_cast<const char*>(kvEntry_Value(entry)), static_cast<std::size_t>(kvEntry_ValueLen(entry)));
    kvEntry_Destroy(entry);
  }
  if (bytes.size() != manifest->size || sha256_hex(bytes) != manifest->digest)
    throw FarmError("farm: blob " + name + ": " + std::to_string(bytes.size()) + " bytes that are not what was written (" + std::to_string(manifest->size) +
                    " bytes, SHA-256 " + manifest->digest + ")");
  return bytes;
}

void Farm::delete_blob(const std::string& name) noexcept {
  const std::optional<Manifest> manifest = current_manifest(impl_->blobs, name);
  kvStore_Delete(impl_->blobs, name.c_str());
  if (manifest) delete_chunks(impl_->blobs, name, *manifest);
}

// ---------------------------------------------------------------------------------------------
void Farm::publish_event(const std::string& job_id, std::string_view kind, std::string_view bytes) noexcept {
  const std::string subject = "radbake.events." + job_id + "." + std::string(kind);
  natsConnection_Publish(impl_->connection, subject.c_str(), bytes.data(), static_cast<int>(bytes.size()));
}

namespace {

void on_event_message(natsConnection*, natsSubscription*, natsMsg* message, void* closure) {
  auto& impl = *static_cast<Farm::Impl*>(closure);
  // radbake.events.<job>.<kind>
  const std::string subject = natsMsg_GetSubject(message);
  const std::size_t kind_at = subject.rfind('.');
  constexpr std::size_t kPrefix = std::char_traits<char>::length("radbake.events.");
  if (kind_at != std::string::npos && kind_at > kPrefix && impl.event_handler) {
    std::string bytes(natsMsg_GetData(message), static_cast<std::size_t>(natsMsg_GetDataLength(message)));
    impl.event_handler(subject.substr(kPrefix, kind_at - kPrefix), subject.substr(kind_at + 1), std::move(bytes));
  }
  natsMsg_Destroy(message);
}

void on_cancel_message(natsConnection*, natsSubscription*, natsMsg* message, void* closure) {
  auto& impl = *static_cast<Farm::Impl*>(closure);
  constexpr std::size_t kPrefix = std::char_traits<char>::length("radbake.cancel.");
  const std::string subject = natsMsg_GetSubject(message);
  if (subject.size() > kPrefix && impl.cancel_handler) impl.cancel_handler(subject.substr(kPrefix));
  natsMsg_Destroy(message);
}

}  // namespace

void Farm::on_events(std::function<void(const std::string&, const std::string&, std::string)> handler) {
  impl_->event_handler = std::move(handler);
  natsSubscription* sub = nullptr;
  check(natsConnection_Subscribe(&sub, impl_->connection, "radbake.events.*.*", on_event_message, impl_.get()), "subscribing to events");
  // Previews are dropped rather than queued without bound behind a slow handler.
  natsSubscription_SetPendingLimits(sub, 4096, 64 << 20);
  impl_->subscriptions.push_back(sub);
}

void Farm::nudge_cancel(const std::string& job_id) noexcept {
  const std::string subject = "radbake.cancel." + job_id;
  natsConnection_Publish(impl_->connection, subject.c_str(), "", 0);
}

void Farm::on_cancel(std::function<void(const std::string&)> handler) {
  impl_->cancel_handler = std::move(handler);
  natsSubscription* sub = nullptr;
  check(natsConnection_Subscribe(&sub, impl_->connection, "radbake.cancel.*", on_cancel_message, impl_.get()), "subscribing to cancels");
  impl_->subscriptions.push_back(sub);
}

}  // namespace radbake::service
