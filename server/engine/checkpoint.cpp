#include "checkpoint.h"

#include <bit>
#include <cstring>

namespace radbake {
namespace {

// The file: this line, the byte length of the metadata as 8 little-endian bytes, the metadata
// (JSON: the identity, the scalars, and the arrays' names and lengths), then the arrays' raw
// values back to back, covered by a 64-bit FNV-1a hash in the metadata, so a truncated or
// damaged file is refused rather than restored.
constexpr std::string_view kMagic = "radbake checkpoint 1\n";
static_assert(std::endian::native == std::endian::little, "checkpoints are written little-endian");

std::uint64_t fnv1a(std::string_view bytes) {
  std::uint64_t hash = 0xcbf29ce484222325ull;
  for (const char c : bytes) hash = (hash ^ static_cast<unsigned char>(c)) * 0x100000001b3ull;
  return hash;
}

nlohmann::json progress_json(const SolverProgress& p) {
  return {{"iteration", p.iteration}, {"shots", p.shots}, {"residual", p.residual}, {"elapsed_ms", p.elapsed_ms}};
}

SolverProgress progress_from(const nlohmann::json& j) {
  return {.iteration = j.at("iteration"), .shots = j.at("shots"), .residual = j.at("residual"), .elapsed_ms = j.at("elapsed_ms")};
}

// Arrays in file order, each named, with their element type.
class ArrayWriter {
 public:
  template <typename T>
  void add(const std::string& name, const std::vector<T>& values) {
    directory_.push_back({{"name", name}, {"type", sizeof(T) == 8 ? "f64" : "f32"}, {"count", values.size()}});
    if (!values.empty()) data_.append(reinterpret_cast<const char*>(values.data()), values.size() * sizeof(T));
  }
  nlohmann::json directory() const { return directory_; }
  const std::string& data() const { return data_; }

 private:
  nlohmann::json directory_ = nlohmann::json::array();
  std::string data_;
};

class ArrayReader {
 public:
  ArrayReader(const nlohmann::json& directory, std::string_view data) : directory_(directory), data_(data) {}
  template <typename T>
  std::vector<T> next(const std::string& name) {
    if (index_ >= directory_.size()) throw CheckpointError("checkpoint: array '" + name + "' missing");
    const nlohmann::json& entry = directory_[index_++];
    if (entry.at("name") != name || entry.at("type") != (sizeof(T) == 8 ? "f64" : "f32"))
      throw CheckpointError("checkpoint: expected array '" + name + "', found '" + entry.at("name").get<std::string>() + "'");
    const std::size_t count = entry.at("count"), bytes = count * sizeof(T);
    if (bytes > data_.size() - offset_) throw CheckpointError("checkpoint: array '" + name + "' runs past the end of the file");
    std::vector<T> values(count);
    if (bytes > 0) std::memcpy(values.data(), data_.data() + offset_, bytes);  // (an empty vector's data() may be null)
    offset_ += bytes;
    return values;
  }
  bool at_end() const { return index_ == directory_.size() && offset_ == data_.size(); }

 private:
  const nlohmann::json& directory_;
  std::string_view data_;
  std::size_t index_ = 0, offset_ = 0;
};

}  // namespace

std::string encode_checkpoint(const nlohmann::json& identity, const Checkpoint& checkpoint) {
  const SolverState& state = checkpoint.state;
  const Solution& s = state.solution;
  ArrayWriter arrays;
  arrays.add("irradiance", s.irradiance);
  arrays.add("radiosity", s.radiosity);
  arrays.add("unshot", s.unshot);
  std::vector<double> history;
  history.reserve(4 * s.history.size());
  for (const SolverProgress& p : s.history)
    history.insert(history.end(), {static_cast<double>(p.iteration), static_cast<double>(p.shots), p.residual, p.elapsed_ms});
  arrays.add("history", history);
  std::vector<double> tail_unshot;
  for (const TailEstimator::Checkpoint& c : state.tail) tail_unshot.push_back(c.unshot);
  arrays.add("tail_unshot", tail_unshot);
  for (const TailEstimator::Checkpoint& c : state.tail) arrays.add("tail_irradiance", c.irradiance);
  for (const std::vector<float>& buffer : state.buffers) arrays.add("buffer", buffer);

  const EnergyBalance& e = s.energy;
  const Solution::Conservation& c = s.conservation;
  const Solution::PassTimes& g = s.gpu_passes;
  const nlohmann::json meta = {
      {"identity", identity},
      {"resumes", checkpoint.resumes},
      {"last", progress_json(s.last)},
      {"chart_residual", s.chart_residual},
      {"tail", {s.tail_share, s.tail_next_bounce}},
      {"chart_residual_evaluated", {s.chart_residual_evaluated_residual, s.chart_residual_evaluated_iteration}},
      {"energy", {e.emitted, e.injected, e.absorbed, e.unshot, e.escaped, e.unfollowed}},
      {"conservation", {c.shots, c.closed, c.scaled_down, c.scaled_up, c.highest_ratio, c.lowest_closed_ratio}},
      {"gpu_passes", {g.visibility_ms, g.receivers_ms, g.conservation_ms, g.apply_ms, g.selection_ms, g.batches}},
      {"map_sides", {s.map_sides.largest_element_shot_w, s.map_sides.maps, s.map_sides.side_sum, s.map_sides.smallest}},
      {"buffers", state.buffers.size()},
      {"arrays", arrays.directory()},
      {"hash", fnv1a(arrays.data())},
  };
  const std::string meta_text = meta.dump();
  std::string out(kMagic);
  const std::uint64_t meta_size = meta_text.size();
  out.append(reinterpret_cast<const char*>(&meta_size), sizeof meta_size);
  out += meta_text;
  out += arrays.data();
  return out;
}

Checkpoint decode_checkpoint(std::string_view bytes, const nlohmann::json& identity) {
  if (!bytes.starts_with(kMagic)) throw CheckpointError("checkpoint: not a radbake checkpoint (or another version)");
  bytes.remove_prefix(kMagic.size());
  std::uint64_t meta_size = 0;
  if (bytes.size() < sizeof meta_size) throw CheckpointError("checkpoint: truncated");
  std::memcpy(&meta_size, bytes.data(), sizeof meta_size);
  bytes.remove_prefix(sizeof meta_size);
  if (meta_size > bytes.size()) throw CheckpointError("checkpoint: truncated");
  nlohmann::json meta;
  try {
    meta = nlohmann::json::parse(bytes.substr(0, meta_size));
  } catch (const nlohmann::json::exception& e) {
    throw CheckpointError(std::string("checkpoint: unreadable metadata: ") + e.what());
  }
  const std::string_view data = bytes.substr(meta_size);
  try {
    if (meta.at("identity") != identity)
      throw CheckpointError("checkpoint: made by another bake (" + meta.at("identity").dump() + ", this bake is " + identity.dump() + ")");
    if (meta.at("hash").get<std::uint64_t>() != fnv1a(data)) throw CheckpointError("checkpoint: damaged (its hash does not match)");
    Checkpoint out;
    out.resumes = meta.at("resumes");
    SolverState& state = out.state;
    Solution& s = state.solution;
    ArrayReader arrays(meta.at("arrays"), data);
    s.irradiance = arrays.next<double>("irradiance");
    s.radiosity = arrays.next<double>("radiosity");
    s.unshot = arrays.next<double>("unshot");
    const std::vector<double> history = arrays.next<double>("history");
    for (std::size_t i = 0; i + 3 < history.size(); i += 4)
      s.history.push_back({.iteration = static_cast<std::int64_t>(history[i]), .shots = static_cast<std::int64_t>(history[i + 1]),
                           .residual = history[i + 2], .elapsed_ms = history[i + 3]});
    for (const double unshot : arrays.next<double>("tail_unshot")) state.tail.push_back({unshot, {}});
    for (TailEstimator::Checkpoint& c : state.tail) c.irradiance = arrays.next<double>("tail_irradiance");
    for (std::size_t b = 0, n = meta.at("buffers"); b < n; ++b) state.buffers.push_back(arrays.next<float>("buffer"));
    if (!arrays.at_end()) throw CheckpointError("checkpoint: data beyond its arrays");
    s.last = progress_from(meta.at("last"));
    s.chart_residual = meta.at("chart_residual");
    s.tail_share = meta.at("tail").at(0);
    s.tail_next_bounce = meta.at("tail").at(1);
    s.chart_residual_evaluated_residual = meta.at("chart_residual_evaluated").at(0);
    s.chart_residual_evaluated_iteration = meta.at("chart_residual_evaluated").at(1);
    const auto& e = meta.at("energy");
    s.energy = {.emitted = e.at(0), .injected = e.at(1), .absorbed = e.at(2), .unshot = e.at(3), .escaped = e.at(4), .unfollowed = e.at(5)};
    const auto& c = meta.at("conservation");
    s.conservation.shots = c.at(0), s.conservation.closed = c.at(1), s.conservation.scaled_down = c.at(2);
    s.conservation.scaled_up = c.at(3), s.conservation.highest_ratio = c.at(4), s.conservation.lowest_closed_ratio = c.at(5);
    const auto& g = meta.at("gpu_passes");
    s.gpu_passes.visibility_ms = g.at(0), s.gpu_passes.receivers_ms = g.at(1), s.gpu_passes.conservation_ms = g.at(2);
    s.gpu_passes.apply_ms = g.at(3), s.gpu_passes.selection_ms = g.at(4), s.gpu_passes.batches = g.at(5);
    const auto& m = meta.at("map_sides");
    s.map_sides = {.largest_element_shot_w = m.at(0), .maps = m.at(1), .side_sum = m.at(2), .smallest = m.at(3)};
    return out;
  } catch (const nlohmann::json::exception& e) {
    throw CheckpointError(std::string("checkpoint: incomplete metadata: ") + e.what());
  }
}

}  // namespace radbake
