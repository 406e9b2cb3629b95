// The coordinator's live dashboard page (http/dashboard.html, compiled in:
// the page needs nothing from the network).
#ifndef MLIN_HTTP_DASHBOARD_H_
#define MLIN_HTTP_DASHBOARD_H_

namespace mlin {

const char* DashboardHtml();

}  // namespace mlin

#endif  // MLIN_HTTP_DASHBOARD_H_
