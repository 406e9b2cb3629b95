#include "http/prometheus.h"

#include <cmath>
#include <cstdlib>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace mlin {

std::string PromEscapeLabel(absl::string_view v) {
  std::string out;
  out.reserve(v.size());
  for (char c : v) {
    if (c == '\\') {
      out += "\\\\";
    } else if (c == '"') {
      out += "\\\"";
    } else if (c == '\n') {
      out += "\\n";
    } else {
      out += c;
    }
  }
  return out;
}

namespace {

std::string EscapeHelp(absl::string_view v) {
  std::string out;
  for (char c : v) {
    if (c == '\\') {
      out += "\\\\";
    } else if (c == '\n') {
      out += "\\n";
    } else {
      out += c;
    }
  }
  return out;
}

}  // namespace

std::string PromValue(double v) {
  if (std::isnan(v)) return "NaN";
  if (std::isinf(v)) return v > 0 ? "+Inf" : "-Inf";
  if (v == std::floor(v) && std::fabs(v) < 9.007199254740992e15) {
    return absl::StrFormat("%.0f", v);
  }
  // The shortest of 15-17 significant digits that reads back as v.
  for (int digits = 15; digits < 17; ++digits) {
    std::string s = absl::StrFormat("%.*g", digits, v);
    if (std::strtod(s.c_str(), nullptr) == v) return s;
  }
  return absl::StrFormat("%.17g", v);
}

void PrometheusText::Family(absl::string_view name, absl::string_view type,
                            absl::string_view help) {
  for (size_t i = 0; i < groups_.size(); ++i) {
    if (groups_[i].name == name) {
      current_ = static_cast<int>(i);
      return;
    }
  }
  groups_.push_back(Group{std::string(name),
                          absl::StrCat("# HELP ", name, " ", EscapeHelp(help),
                                       "\n", "# TYPE ", name, " ", type, "\n"),
                          ""});
  current_ = static_cast<int>(groups_.size()) - 1;
}

void PrometheusText::Sample(absl::string_view name, const PromLabels& labels,
                            double value) {
  if (current_ < 0) {  // a sample before any family: a family of its own
    groups_.push_back(Group{std::string(name), "", ""});
    current_ = static_cast<int>(groups_.size()) - 1;
  }
  std::string& out = groups_[current_].samples;
  absl::StrAppend(&out, name);
  if (!labels.empty() || !common_.empty()) {
    out += '{';
    bool first = true;
    const PromLabels* sets[] = {&common_, &labels};
    for (const PromLabels* set : sets) {
      for (const auto& [k, v] : *set) {
        if (!first) out += ',';
        first = false;
        absl::StrAppend(&out, k, "=\"", PromEscapeLabel(v), "\"");
      }
    }
    out += '}';
  }
  absl::StrAppend(&out, " ", PromValue(value), "\n");
}

std::string PrometheusText::text() const {
  std::string out;
  for (const Group& g : groups_) absl::StrAppend(&out, g.header, g.samples);
  return out;
}

void PrometheusText::Metric(absl::string_view name, absl::string_view type,
                            absl::string_view help, double value) {
  Family(name, type, help);
  Sample(name, value);
}

void PrometheusText::ByLabel(
    absl::string_view name, absl::string_view type, absl::string_view help,
    absl::string_view label,
    const std::vector<std::pair<std::string, double>>& samples) {
  Family(name, type, help);
  for (const auto& [value_of_label, value] : samples) {
    Sample(name, {{std::string(label), value_of_label}}, value);
  }
}

void PrometheusText::Histogram(absl::string_view name, absl::string_view help,
                               const std::vector<double>& bounds,
                               const std::vector<long long>& counts,
                               double sum) {
  Family(name, "histogram", help);
  long long cumulative = 0;
  const std::string bucket = absl::StrCat(name, "_bucket");
  for (size_t i = 0; i < bounds.size(); ++i) {
    if (i < counts.size()) cumulative += counts[i];
    Sample(bucket, {{"le", PromValue(bounds[i])}},
           static_cast<double>(cumulative));
  }
  for (size_t i = bounds.size(); i < counts.size(); ++i)
    cumulative += counts[i];
  Sample(bucket, {{"le", "+Inf"}}, static_cast<double>(cumulative));
  Sample(absl::StrCat(name, "_sum"), sum);
  Sample(absl::StrCat(name, "_count"), static_cast<double>(cumulative));
}

}  // namespace mlin
