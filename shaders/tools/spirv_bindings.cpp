// Build step: one compiled shader (SPIR-V) in, one C++ header out, holding the module as an array
// and each of its descriptor bindings as a named constant:
//     inline constexpr std::uint32_t receivers_comp_spv[] = {...};
//     namespace receivers_comp_binding { inline constexpr std::uint32_t ShotFactor = 8; ... }
// so the binding numbers are written once, in the GLSL, and C++ that names a binding the shader
// no longer declares does not compile.
//
// usage: spirv_bindings <module.spv> <symbol> <header.h>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <iterator>
#include <sstream>
#include <vector>

#include "spirv_reflect.h"

int main(int argc, char** argv) {
  if (argc != 4) {
    std::cerr << "usage: spirv_bindings <module.spv> <symbol> <header.h>\n";
    return 2;
  }
  const std::string spv_path = argv[1], symbol = argv[2], header_path = argv[3];
  std::ifstream in(spv_path, std::ios::binary);
  const std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (!in.good() && !in.eof()) {
    std::cerr << "spirv_bindings: " << spv_path << ": cannot be read\n";
    return 1;
  }
  if (bytes.size() % 4 != 0) {
    std::cerr << "spirv_bindings: " << spv_path << ": " << bytes.size() << " bytes is not a whole number of SPIR-V words\n";
    return 1;
  }
  std::vector<std::uint32_t> words(bytes.size() / 4);
  for (std::size_t w = 0; w < words.size(); ++w)
    for (int b = 0; b < 4; ++b) words[w] |= std::uint32_t(static_cast<unsigned char>(bytes[4 * w + b])) << (8 * b);
  std::vector<radbake::spirv::Binding> bindings;
  try {
    bindings = radbake::spirv::reflect(words, spv_path);
  } catch (const radbake::spirv::ReflectError& e) {
    std::cerr << "spirv_bindings: " << e.what() << "\n";
    return 1;
  }
  std::ostringstream out;
  out << "// Generated from " << spv_path << " by shaders/tools/spirv_bindings.cpp: do not edit.\n"
      << "#pragma once\n#include <cstdint>\n\n"
      << "inline constexpr std::uint32_t " << symbol << "_spv[] = {";
  for (std::size_t w = 0; w < words.size(); ++w) {
    char word[16];
    std::snprintf(word, sizeof word, "0x%08x", words[w]);
    out << (w % 8 == 0 ? "\n    " : " ") << word << ",";
  }
  out << "\n};\n\n// The module's descriptor bindings (set 0), by the name the GLSL gives each.\n"
      << "namespace " << symbol << "_binding {\n";
  for (const auto& b : bindings) out << "inline constexpr std::uint32_t " << b.name << " = " << b.binding << ";\n";
  out << "}  // namespace " << symbol << "_binding\n";
  std::ofstream header(header_path, std::ios::binary | std::ios::trunc);
  header << out.str();
  header.close();
  if (!header) {
    std::cerr << "spirv_bindings: " << header_path << ": cannot be written\n";
    return 1;
  }
  return 0;
}
