#include "http_util.h"

#include <algorithm>
#include <cctype>

#include "api_error.h"

namespace radbake::service {
namespace {

ApiError bad_request(const std::string& message, const std::string& field = {}) {
  return ApiError(400, "bad_request", message, field);
}

int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

std::string lower(std::string_view text) {
  std::string out(text);
  std::transform(out.begin(), out.end(), out.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return out;
}

std::string_view trim(std::string_view text) {
  while (!text.empty() && (text.front() == ' ' || text.front() == '\t')) text.remove_prefix(1);
  while (!text.empty() && (text.back() == ' ' || text.back() == '\t')) text.remove_suffix(1);
  return text;
}

// `value; a=b; c="d"` -> parameters by lower-cased name, quotes removed.
std::map<std::string, std::string> header_parameters(std::string_view value) {
  std::map<std::string, std::string> params;
  std::size_t pos = value.find(';');
  while (pos != std::string_view::npos) {
    std::size_t next = value.find(';', pos + 1);
    // A quoted value may itself contain ';'.
    const std::size_t eq = value.find('=', pos + 1);
    if (eq != std::string_view::npos && eq + 1 < value.size() && value[eq + 1] == '"') {
      const std::size_t close = value.find('"', eq + 2);
      if (close == std::string_view::npos) throw bad_request("header parameter with an unterminated quote: " + std::string(value));
      params[lower(trim(value.substr(pos + 1, eq - pos - 1)))] = std::string(value.substr(eq + 2, close - eq - 2));
      next = value.find(';', close);
    } else if (eq != std::string_view::npos && (next == std::string_view::npos || eq < next)) {
      const std::size_t end = next == std::string_view::npos ? value.size() : next;
      params[lower(trim(value.substr(pos + 1, eq - pos - 1)))] = std::string(trim(value.substr(eq + 1, end - eq - 1)));
    }
    pos = next;
  }
  return params;
}

}  // namespace

std::string percent_decode(std::string_view text, bool plus_is_space) {
  std::string out;
  out.reserve(text.size());
  for (std::size_t i = 0; i < text.size(); ++i) {
    if (text[i] == '%') {
      const int hi = i + 2 < text.size() ? hex_value(text[i + 1]) : -1, lo = i + 2 < text.size() ? hex_value(text[i + 2]) : -1;
      if (hi < 0 || lo < 0) throw bad_request("bad percent-encoding in '" + std::string(text) + "'");
      out += static_cast<char>(hi * 16 + lo);
      i += 2;
    } else if (text[i] == '+' && plus_is_space) {
      out += ' ';
    } else {
      out += text[i];
    }
  }
  return out;
}

Target parse_target(std::string_view target) {
  Target out;
  const std::size_t question = target.find('?');
  std::string_view path = target.substr(0, question);
  while (!path.empty()) {
    const std::size_t slash = path.find('/');
    const std::string_view segment = path.substr(0, slash);
    if (!segment.empty()) out.segments.push_back(percent_decode(segment, false));
    if (slash == std::string_view::npos) break;
    path.remove_prefix(slash + 1);
  }
  if (question == std::string_view::npos) return out;
  std::string_view query = target.substr(question + 1);
  while (!query.empty()) {
    const std::size_t amp = query.find('&');
    const std::string_view item = query.substr(0, amp);
    if (!item.empty()) {
      const std::size_t eq = item.find('=');
      out.query.emplace_back(percent_decode(item.substr(0, eq), true),
                             eq == std::string_view::npos ? std::string() : percent_decode(item.substr(eq + 1), true));
    }
    if (amp == std::string_view::npos) break;
    query.remove_prefix(amp + 1);
  }
  return out;
}

std::vector<MultipartPart> parse_multipart(std::string_view content_type, std::string_view body) {
  const auto params = header_parameters(content_type);
  const auto boundary_param = params.find("boundary");
  if (boundary_param == params.end() || boundary_param->second.empty())
    throw bad_request("multipart/form-data without a boundary parameter", "Content-Type");
  const std::string delimiter = "--" + boundary_param->second;
  std::vector<MultipartPart> parts;
  std::size_t pos = body.find(delimiter);
  if (pos == std::string_view::npos) throw bad_request("multipart body has no boundary line '" + delimiter + "'");
  while (true) {
    pos += delimiter.size();
    if (body.substr(pos, 2) == "--") return parts;  // the closing delimiter
    if (body.substr(pos, 2) != "\r\n") throw bad_request("multipart part " + std::to_string(parts.size() + 1) + ": boundary line not followed by CRLF");
    pos += 2;
    const std::size_t headers_end = body.find("\r\n\r\n", pos);
    if (headers_end == std::string_view::npos) throw bad_request("multipart part " + std::to_string(parts.size() + 1) + ": headers never end");
    MultipartPart part;
    std::string_view headers = body.substr(pos, headers_end - pos);
    while (!headers.empty()) {
      const std::size_t eol = headers.find("\r\n");
      const std::string_view line = headers.substr(0, eol);
      const std::size_t colon = line.find(':');
      if (colon != std::string_view::npos) {
        const std::string name = lower(trim(line.substr(0, colon)));
        const std::string_view value = trim(line.substr(colon + 1));
        if (name == "content-disposition") {
          const auto disposition = header_parameters(value);
          if (auto it = disposition.find("name"); it != disposition.end()) part.name = it->second;
          if (auto it = disposition.find("filename"); it != disposition.end()) part.filename = it->second;
        } else if (name == "content-type") {
          part.content_type = std::string(value);
        }
      }
      if (eol == std::string_view::npos) break;
      headers.remove_prefix(eol + 2);
    }
    const std::size_t body_start = headers_end + 4;
    const std::size_t next = body.find("\r\n" + delimiter, body_start);
    if (next == std::string_view::npos)
      throw bad_request("multipart part '" + part.name + "' is truncated: no closing boundary");
    part.body = body.substr(body_start, next - body_start);
    parts.push_back(std::move(part));
    pos = next + 2;
  }
}

namespace {

// "[::1]:8080" -> "[::1]", "localhost:8080" -> "localhost", "127.0.0.1" -> "127.0.0.1".
std::string host_name(std::string_view host) {
  if (!host.empty() && host.front() == '[') {
    const auto close = host.find(']');
    return lower(host.substr(0, close == std::string_view::npos ? host.size() : close + 1));
  }
  return lower(host.substr(0, host.find(':')));
}

}  // namespace

std::string cross_site_refusal(const CrossSitePolicy& policy, std::string_view host, std::string_view origin, bool state_changing) {
  if (policy.loopback && !host.empty()) {
    const std::string name = host_name(host);
    const bool local = name == "localhost" || name == "127.0.0.1" || name == "[::1]";
    const bool allowed = std::any_of(policy.allowed_hosts.begin(), policy.allowed_hosts.end(),
                                     [&](const std::string& h) { return lower(h) == name; });
    if (!local && !allowed)
      return "Host: '" + std::string(host) + "' is not this machine; a daemon on loopback answers to localhost, 127.0.0.1 and [::1] " +
             "(more with --allow-host)";
  }
  if (!state_changing || origin.empty()) return "";
  const std::string from = lower(origin);
  for (const std::string& allowed : policy.allowed_origins)
    if (allowed == "*" || lower(allowed) == from) return "";
  if (!host.empty() && (from == "http://" + lower(host) || from == "https://" + lower(host))) return "";
  return "Origin: '" + std::string(origin) + "' may not change jobs here: only the daemon's own page may (more with --allow-origin)";
}

const std::string* query_value(const Target& t, std::string_view key) {
  for (const auto& [k, v] : t.query)
    if (k == key) return &v;
  return nullptr;
}

double query_number(const Target& t, std::string_view key, double fallback, double lo, double hi) {
  const std::string* text = query_value(t, key);
  if (!text) return fallback;
  std::size_t used = 0;
  double value = 0;
  try {
    value = std::stod(*text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != text->size() || !(value >= lo && value <= hi))
    throw bad_request(std::string(key) + ": must be a number in " + std::to_string(lo) + ".." + std::to_string(hi) + ", got '" + *text + "'",
                      std::string(key));
  return value;
}

PreviewRequest parse_preview_request(const Target& t) {
  PreviewRequest out;
  if (const std::string* format = query_value(t, "preview")) {
    if (*format == "half") out.format = PreviewRequest::Format::half;
    else if (*format == "none") out.format = PreviewRequest::Format::none;
    else if (*format != "png") throw bad_request("preview: must be png, half or none, got '" + *format + "'", "preview");
  }
  out.max_size = static_cast<int>(query_number(t, "preview_size", 256, 16, 1024));
  out.hz = query_number(t, "preview_hz", 2, 0.1, 30);
  return out;
}

}  // namespace radbake::service
