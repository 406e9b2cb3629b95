// The Prometheus text exposition format (version 0.0.4), written: families
// with HELP and TYPE, samples with escaped labels, histograms with
// cumulative buckets. Names follow Prometheus's conventions (the caller's
// job): an `mlin_` prefix, base units, `_total` on counters, `_info` gauges
// of value 1 for build facts.
#ifndef MLIN_HTTP_PROMETHEUS_H_
#define MLIN_HTTP_PROMETHEUS_H_

#include <string>
#include <utility>
#include <vector>

#include "absl/strings/string_view.h"

namespace mlin {

inline constexpr char kPrometheusContentType[] =
    "text/plain; version=0.0.4; charset=utf-8";

using PromLabels = std::vector<std::pair<std::string, std::string>>;

class PrometheusText {
 public:
  // Starts a family: `type` is counter, gauge or histogram. A family
  // started again (another run's series, say) is the same family: its
  // samples join the first's, under one HELP and TYPE, as the format
  // requires.
  void Family(absl::string_view name, absl::string_view type,
              absl::string_view help);
  // Labels put first on every sample from here on (e.g. {run="a"} while one
  // run's series are written); empty: none.
  void SetCommonLabels(PromLabels labels) { common_ = std::move(labels); }
  // One sample of the family just started (name may add a suffix: a
  // histogram's _bucket, _sum, _count).
  void Sample(absl::string_view name, const PromLabels& labels, double value);
  void Sample(absl::string_view name, double value) { Sample(name, {}, value); }
  // A family of one sample without labels: `type` is counter or gauge.
  void Metric(absl::string_view name, absl::string_view type,
              absl::string_view help, double value);
  // A family of one sample per `label` value, in the order given.
  void ByLabel(absl::string_view name, absl::string_view type,
               absl::string_view help, absl::string_view label,
               const std::vector<std::pair<std::string, double>>& samples);
  // A whole histogram family: `counts` per bucket (not cumulative), the
  // last above every bound.
  void Histogram(absl::string_view name, absl::string_view help,
                 const std::vector<double>& bounds,
                 const std::vector<long long>& counts, double sum);

  // The page: every family in the order first started.
  std::string text() const;

 private:
  struct Group {
    std::string name, header, samples;
  };
  std::vector<Group> groups_;
  int current_ = -1;  // the family Sample writes to (index in groups_)
  PromLabels common_;
};

// Escaped for a label value (backslash, double quote, newline).
std::string PromEscapeLabel(absl::string_view v);
// A sample value: integers exactly, others round-trip (%.17g); +Inf, -Inf,
// NaN as the format spells them.
std::string PromValue(double v);

}  // namespace mlin

#endif  // MLIN_HTTP_PROMETHEUS_H_
