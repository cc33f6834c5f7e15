// The passes of one submission, in order, and the barriers between them. Each pass says which
// buffers it touches (its descriptor set's reflected uses, DescriptorSet::buffer_uses, plus any
// the pass touches outside a shader: a fill, an indirect draw); before recording a pass the
// sequence emits one barrier for what it needs after the earlier passes:
//   read after write and write after write: a memory dependency from the writer's stages,
//   write after read: an execution dependency on the readers' stages.
// A pass no longer guesses who consumes its output, and a pass added, moved or left out (a scene
// without interreflection skips shot_apply's onward unshot) gets exactly the barriers it needs.
// Barriers inside a pass (visibility's sort, scan and draws) stay in the pass.
//
// Between submissions: a submission starts with a full barrier from everything before it on the
// queue (the previous batch, waited for, so it costs nothing), and finish_for_host() makes every
// write of this one visible to the host reads after the wait.
//
// With a BufferDump, every buffer a pass writes is copied out right after the pass, so a batch's
// intermediate state can be read pass by pass (RADBAKE_GPU_DUMP, docs/gpu.md).
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "descriptors.h"

namespace radbake::gpu {

// Copies of the buffers each pass of one submission wrote, taken as the pass ended.
class BufferDump {
 public:
  explicit BufferDump(const Context& context) : context_(context) {}
  // Records the copy of `use.buffer` after pass `pass` (its number in the submission).
  void copy(const vk::raii::CommandBuffer& cmd, std::size_t pass, const std::string& pass_name, const BufferUse& use);
  // After the submission's wait: one file per copy, <dir>/<pass number>-<pass>-<buffer>.bin,
  // the buffer's bytes as they are. Throws std::runtime_error naming a file that cannot be written.
  void write(const std::filesystem::path& dir) const;

 private:
  struct Copy {
    std::string file;
    Buffer staging;
  };
  const Context& context_;
  std::vector<Copy> copies_;
};

class PassSequence {
 public:
  // Starts the submission's passes with the full barrier from what came before. `dump`: may be
  // null.
  PassSequence(const Context& context, const vk::raii::CommandBuffer& cmd, BufferDump* dump = nullptr);

  // Records `record` under a debug label named `name`, after the barrier `uses` need.
  void run(const char* name, const std::vector<BufferUse>& uses, const std::function<void()>& record);
  // The barrier that makes the writes of this submission visible to host reads after its fence.
  void finish_for_host();

  // Every barrier emitted, for tests: the pass it preceded and what it waited for.
  struct Emitted {
    std::string before_pass;
    vk::PipelineStageFlags src_stages, dst_stages;
    vk::AccessFlags src_access, dst_access;
  };
  const std::vector<Emitted>& emitted() const { return emitted_; }

 private:
  // Per buffer, since its last write: where and how it was written, the stages that read it, and
  // the (stages, accesses) barriers have made the write visible to.
  struct Last {
    vk::PipelineStageFlags write_stages, read_stages;
    vk::AccessFlags write_access;
    std::vector<std::pair<vk::PipelineStageFlags, vk::AccessFlags>> synced;
  };
  const Context& context_;
  const vk::raii::CommandBuffer& cmd_;
  BufferDump* dump_;
  std::unordered_map<const Buffer*, Last> last_;
  vk::PipelineStageFlags written_stages_;
  vk::AccessFlags written_access_;
  std::size_t passes_ = 0;
  std::vector<Emitted> emitted_;
};

}  // namespace radbake::gpu
