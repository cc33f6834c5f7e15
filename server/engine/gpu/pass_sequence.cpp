#include "pass_sequence.h"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <stdexcept>

namespace radbake::gpu {

void BufferDump::copy(const vk::raii::CommandBuffer& cmd, std::size_t pass, const std::string& pass_name, const BufferUse& use) {
  const vk::MemoryBarrier written{.srcAccessMask = use.writes, .dstAccessMask = vk::AccessFlagBits::eTransferRead};
  cmd.pipelineBarrier(use.stages, vk::PipelineStageFlagBits::eTransfer, {}, written, nullptr, nullptr);
  char number[8];
  std::snprintf(number, sizeof number, "%02zu", pass);
  Copy out{.file = std::string(number) + "-" + pass_name + "-" + use.name + ".bin",
           .staging = context_.create_buffer(use.buffer->size, vk::BufferUsageFlagBits::eTransferDst, Memory::host)};
  cmd.copyBuffer(*use.buffer->buffer, *out.staging.buffer, vk::BufferCopy{.srcOffset = 0, .dstOffset = 0, .size = use.buffer->size});
  // The pass's next readers wait on the copy too: it reads what they may overwrite.
  const vk::MemoryBarrier copied{.srcAccessMask = vk::AccessFlagBits::eTransferWrite, .dstAccessMask = vk::AccessFlagBits::eHostRead};
  cmd.pipelineBarrier(vk::PipelineStageFlagBits::eTransfer, vk::PipelineStageFlagBits::eHost | vk::PipelineStageFlagBits::eAllCommands, {},
                      copied, nullptr, nullptr);
  copies_.push_back(std::move(out));
}

void BufferDump::write(const std::filesystem::path& dir) const {
  std::filesystem::create_directories(dir);
  for (const Copy& c : copies_) {
    std::ofstream file(dir / c.file, std::ios::binary | std::ios::trunc);
    file.write(static_cast<const char*>(c.staging.mapped), static_cast<std::streamsize>(c.staging.size));
    if (!file) throw std::runtime_error((dir / c.file).string() + ": cannot be written");
  }
}

PassSequence::PassSequence(const Context& context, const vk::raii::CommandBuffer& cmd, BufferDump* dump)
    : context_(context), cmd_(cmd), dump_(dump) {
  // Whatever ran before on the queue (the previous batch, waited for) and the host's writes.
  const vk::MemoryBarrier before{.srcAccessMask = vk::AccessFlagBits::eMemoryWrite,
                                 .dstAccessMask = vk::AccessFlagBits::eMemoryRead | vk::AccessFlagBits::eMemoryWrite};
  cmd_.pipelineBarrier(vk::PipelineStageFlagBits::eAllCommands, vk::PipelineStageFlagBits::eAllCommands, {}, before, nullptr, nullptr);
}

void PassSequence::run(const char* name, const std::vector<BufferUse>& uses, const std::function<void()>& record) {
  vk::PipelineStageFlags src, dst;
  vk::AccessFlags src_access, dst_access;
  for (const BufferUse& use : uses) {
    const auto it = last_.find(use.buffer);
    if (it == last_.end()) continue;
    const Last& last = it->second;
    // Read or write after write, unless an earlier barrier already made the write visible to these
    // stages for these accesses.
    const vk::AccessFlags access = use.reads | use.writes;
    const bool synced = std::any_of(last.synced.begin(), last.synced.end(), [&](const auto& to) {
      return !(use.stages & ~to.first) && !(access & ~to.second);
    });
    if (last.write_stages && !synced) {
      src |= last.write_stages, src_access |= last.write_access;
      dst |= use.stages, dst_access |= use.reads | use.writes;
    }
    if (use.writes && last.read_stages) src |= last.read_stages, dst |= use.stages;  // write after read
  }
  if (src) {
    const vk::MemoryBarrier barrier{.srcAccessMask = src_access, .dstAccessMask = dst_access};
    cmd_.pipelineBarrier(src, dst, {}, barrier, nullptr, nullptr);
    emitted_.push_back({name, src, dst, src_access, dst_access});
    // A barrier is global: every write it covers is now visible at its destination stages.
    for (auto& [buffer, last] : last_)
      if (last.write_stages && !(last.write_stages & ~src) && !(last.write_access & ~src_access)) last.synced.emplace_back(dst, dst_access);
  }
  {
    const PassLabel label(context_, cmd_, name);
    record();
  }
  ++passes_;
  for (const BufferUse& use : uses) {
    Last& last = last_[use.buffer];
    if (use.writes) {
      last = Last{.write_stages = use.stages, .read_stages = {}, .write_access = use.writes, .synced = {}};
      written_stages_ |= use.stages, written_access_ |= use.writes;
      if (dump_) dump_->copy(cmd_, passes_, name, use);
    } else if (use.reads) {
      last.read_stages |= use.stages;
    }
  }
}

void PassSequence::finish_for_host() {
  if (!written_stages_) return;
  const vk::MemoryBarrier barrier{.srcAccessMask = written_access_, .dstAccessMask = vk::AccessFlagBits::eHostRead};
  cmd_.pipelineBarrier(written_stages_, vk::PipelineStageFlagBits::eHost, {}, barrier, nullptr, nullptr);
  emitted_.push_back({"host", written_stages_, vk::PipelineStageFlagBits::eHost, written_access_, vk::AccessFlagBits::eHostRead});
}

}  // namespace radbake::gpu
