// A scene field set by its path (scenefile.hpp, apply_setting): the walk down
// the proto scene through protobuf's reflection, so that every field of
// scene.proto can be set without a list of them here.
#include <google/protobuf/descriptor.h>
#include <google/protobuf/message.h>

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "granflow/scene_error.hpp"
#include "granflow/scenefile.hpp"
#include "granflow/v1/scene.pb.h"

namespace granflow {
namespace {

using google::protobuf::Descriptor;
using google::protobuf::FieldDescriptor;
using google::protobuf::Message;
using google::protobuf::Reflection;

constexpr std::size_t kMaxSegments = 16;

struct Segment {
  std::string_view name;
  std::optional<std::size_t> index;  // "[i]"
};

// What to quote of the user's text in a message: printable ASCII, at most 64
// bytes, the rest elided.
std::string quote(std::string_view text) {
  std::string out;
  for (char c : text.substr(0, 64)) out += (c >= 0x20 && c < 0x7f) ? c : '?';
  if (text.size() > 64) out += "...";
  return "'" + out + "'";
}

std::vector<Segment> split(std::string_view path, const std::string& where) {
  if (path.empty()) throw SceneError(where, "is empty; give a field path such as run.time_step");
  std::vector<Segment> out;
  std::size_t start = 0;
  for (;;) {
    const std::size_t dot = path.find('.', start);
    std::string_view part = path.substr(start, dot == std::string_view::npos ? dot : dot - start);
    Segment seg;
    if (const std::size_t open = part.find('['); open != std::string_view::npos) {
      const std::string_view digits = part.substr(open + 1, part.size() - open - 2);
      std::size_t i = 0;
      const auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), i);
      if (part.back() != ']' || digits.empty() || ec != std::errc() ||
          end != digits.data() + digits.size())
        throw SceneError(where, quote(part) + " is not NAME or NAME[INDEX] with INDEX a number");
      seg.index = i;
      part = part.substr(0, open);
    }
    if (part.empty()) throw SceneError(where, "has an empty field name in " + quote(path));
    seg.name = part;
    out.push_back(seg);
    if (out.size() > kMaxSegments)
      throw SceneError(where, "has more than " + std::to_string(kMaxSegments) + " parts");
    if (dot == std::string_view::npos) return out;
    start = dot + 1;
  }
}

std::string field_names(const Descriptor* d) {
  std::string out;
  for (int i = 0; i < d->field_count(); ++i) out += (i ? ", " : "") + d->field(i)->name();
  return out;
}

const FieldDescriptor* find_field(const Descriptor* d, std::string_view name,
                                  const std::string& where, const std::string& parent) {
  const std::string n(name);
  const FieldDescriptor* f = d->FindFieldByName(n);
  if (!f) f = d->FindFieldByCamelcaseName(n);
  if (!f)
    throw SceneError(where, "no field " + quote(name) + " in " +
                                (parent.empty() ? "the scene" : parent) + " (" + d->name() +
                                ": " + field_names(d) + ")");
  return f;
}

// The text as a finite double, the whole of it.
double parse_double(const std::string& text, const std::string& where) {
  double x = 0.0;
  const char* first = text.data();
  const char* last = first + text.size();
  const auto [end, ec] = std::from_chars(first, last, x);
  if (text.empty() || ec == std::errc::invalid_argument || end != last)
    throw SceneError(where, quote(text) + " is not a number");
  if (ec == std::errc::result_out_of_range || !std::isfinite(x))
    throw SceneError(where, quote(text) + " is not a finite double");
  return x;
}

template <class Int>
Int parse_integer(const std::string& text, const std::string& where) {
  Int x = 0;
  const char* first = text.data();
  const char* last = first + text.size();
  const auto [end, ec] = std::from_chars(first, last, x);
  if (ec == std::errc::result_out_of_range)
    throw SceneError(where, quote(text) + " is out of range (" +
                                std::to_string(std::numeric_limits<Int>::min()) + " to " +
                                std::to_string(std::numeric_limits<Int>::max()) + ")");
  if (text.empty() || ec != std::errc() || end != last)
    throw SceneError(where, quote(text) + " is not an integer");
  return x;
}

bool parse_bool(const std::string& text, const std::string& where) {
  if (text == "true") return true;
  if (text == "false") return false;
  throw SceneError(where, quote(text) + " is not true or false");
}

void set_scalar(Message& m, const FieldDescriptor* f, std::optional<std::size_t> index,
                const std::string& text, const std::string& where) {
  const Reflection* r = m.GetReflection();
  const int i = index ? static_cast<int>(*index) : 0;
  const bool list = f->is_repeated();
  switch (f->cpp_type()) {
    case FieldDescriptor::CPPTYPE_DOUBLE: {
      const double x = parse_double(text, where);
      list ? r->SetRepeatedDouble(&m, f, i, x) : r->SetDouble(&m, f, x);
      return;
    }
    case FieldDescriptor::CPPTYPE_FLOAT: {
      const double x = parse_double(text, where);
      if (std::abs(x) > std::numeric_limits<float>::max())
        throw SceneError(where, quote(text) + " is out of a float's range");
      list ? r->SetRepeatedFloat(&m, f, i, static_cast<float>(x))
           : r->SetFloat(&m, f, static_cast<float>(x));
      return;
    }
    case FieldDescriptor::CPPTYPE_INT32: {
      const auto x = parse_integer<std::int32_t>(text, where);
      list ? r->SetRepeatedInt32(&m, f, i, x) : r->SetInt32(&m, f, x);
      return;
    }
    case FieldDescriptor::CPPTYPE_INT64: {
      const auto x = parse_integer<std::int64_t>(text, where);
      list ? r->SetRepeatedInt64(&m, f, i, x) : r->SetInt64(&m, f, x);
      return;
    }
    case FieldDescriptor::CPPTYPE_UINT32: {
      const auto x = parse_integer<std::uint32_t>(text, where);
      list ? r->SetRepeatedUInt32(&m, f, i, x) : r->SetUInt32(&m, f, x);
      return;
    }
    case FieldDescriptor::CPPTYPE_UINT64: {
      const auto x = parse_integer<std::uint64_t>(text, where);
      list ? r->SetRepeatedUInt64(&m, f, i, x) : r->SetUInt64(&m, f, x);
      return;
    }
    case FieldDescriptor::CPPTYPE_BOOL: {
      const bool x = parse_bool(text, where);
      list ? r->SetRepeatedBool(&m, f, i, x) : r->SetBool(&m, f, x);
      return;
    }
    case FieldDescriptor::CPPTYPE_STRING:
      list ? r->SetRepeatedString(&m, f, i, text) : r->SetString(&m, f, text);
      return;
    default:
      throw SceneError(where, "is a field of a type that cannot be set by a setting");
  }
}

}  // namespace

void apply_setting(v1::Scene& proto, const v1::SceneSetting& setting) {
  const std::string& path = setting.path();
  // Bounded before any of it is quoted or split.
  if (path.size() > kMaxSettingPathBytes)
    throw SceneError("settings.path", std::to_string(path.size()) + " bytes; at most " +
                                          std::to_string(kMaxSettingPathBytes));
  const std::string& where = path;
  if (setting.value().size() > kMaxSettingValueBytes)
    throw SceneError(where, "the value has " + std::to_string(setting.value().size()) +
                                " bytes; at most " + std::to_string(kMaxSettingValueBytes));
  const std::vector<Segment> segments = split(path, where);
  // An absent measure section means the paper's measurements: made explicit before
  // one of its settings goes in, so that the others stay.
  if (segments.front().name == "measure" && !proto.has_measure()) explicit_measure(proto);
  Message* m = &proto;
  std::string parent;  // the path walked so far, for the messages
  for (std::size_t k = 0; k < segments.size(); ++k) {
    const Segment& seg = segments[k];
    const Reflection* r = m->GetReflection();
    const FieldDescriptor* f = find_field(m->GetDescriptor(), seg.name, where, parent);
    const std::string here = (parent.empty() ? "" : parent + ".") + f->name();
    if (f->is_repeated() != seg.index.has_value())
      throw SceneError(where, f->is_repeated()
                                  ? here + " is a list: name an entry, " + here + "[0]"
                                  : here + " is not a list: it takes no [index]");
    if (seg.index) {
      const auto size = static_cast<std::size_t>(r->FieldSize(*m, f));
      if (*seg.index >= size)
        throw SceneError(where, here + " has " + std::to_string(size) + " entries: [" +
                                    std::to_string(*seg.index) + "] is not one of them " +
                                    "(a setting changes an entry, it adds none)");
    }
    const bool last = k + 1 == segments.size();
    const bool message = f->cpp_type() == FieldDescriptor::CPPTYPE_MESSAGE;
    if (last) {
      if (message)
        throw SceneError(where, here + " is a message (" + f->message_type()->name() + ": " +
                                    field_names(f->message_type()) + "); name one of its fields");
      set_scalar(*m, f, seg.index, setting.value(), where);
      return;
    }
    if (!message)
      throw SceneError(where, here + " is a value, not a message: it has no field " +
                                  quote(segments[k + 1].name));
    if (const auto* oneof = f->real_containing_oneof()) {
      const FieldDescriptor* set = r->GetOneofFieldDescriptor(*m, oneof);
      if (set && set != f)
        throw SceneError(where, here + ": the scene's " + oneof->name() + " is " + set->name() +
                                    "; a setting does not replace it with " + f->name());
    }
    m = seg.index ? r->MutableRepeatedMessage(m, f, static_cast<int>(*seg.index))
                  : r->MutableMessage(m, f);
    parent = here;
    if (seg.index) parent.append("[").append(std::to_string(*seg.index)).append("]");
  }
}

}  // namespace granflow
