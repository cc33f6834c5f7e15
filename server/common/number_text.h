// A number as a person would write it in a message: 3600, 0.5, 1e+07. One helper, so that every
// message the engine and the daemon write spells numbers alike.
#pragma once

#include <cstdio>
#include <string>

namespace radbake {

// printf's %g with `significant` digits (6, as an ostream writes a double).
inline std::string number_text(double value, int significant = 6) {
  char text[32];
  std::snprintf(text, sizeof text, "%.*g", significant, value);
  return text;
}

}  // namespace radbake
