// libFuzzer target: any text as settings, one key=value per line, through parse_settings (issue
// 19 item 4): a setting it cannot take is a SettingsError naming the key, never a crash.
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "settings.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::vector<std::string> lines(1);
  for (std::size_t i = 0; i < size; ++i) {
    if (data[i] == '\n') lines.emplace_back();
    else lines.back() += static_cast<char>(data[i]);
  }
  try {
    (void)radbake::parse_settings(lines);
  } catch (const radbake::SettingsError&) {
  }
  return 0;
}
