#include "status.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

namespace ettrack {

const char* to_string(Status status) {
    switch (status) {
        case Status::Tracking: return "tracking";
        case Status::Uncertain: return "uncertain";
        case Status::Lost: return "lost";
    }
    return "tracking";
}

namespace detail {

const std::vector<std::string>& status_quantities() {
    static const std::vector<std::string> q = {"score", "logit", "max_logit", "margin", "psr", "p_max", "p_margin",
                                               "p_psr"};
    return q;
}

std::string status_problem(const StatusParams& p, const std::string& quantity) {
    static const std::vector<std::string> bounded_quantities = {"score", "p_max", "p_margin"};
    const bool bounded = std::count(bounded_quantities.begin(), bounded_quantities.end(), quantity) > 0;
    const double lo = p.lost_below, hi = p.track_above;
    std::ostringstream s;
    if (!(std::isfinite(lo) && std::isfinite(hi) && lo <= hi && (!bounded || (0.0 <= lo && hi <= 1.0)))) {
        s << "status thresholds for '" << quantity << "' need "
          << (bounded ? "0 <= lost_below <= track_above <= 1" : "finite lost_below <= track_above")
          << ", got lost_below=" << lo << ", track_above=" << hi;
    } else if (p.frames < 1) {
        s << "status frames must be a whole number >= 1, got " << p.frames;
    }
    return s.str();
}

Status StatusFilter::update(double score) {
    const double s = std::isfinite(score) ? score : -std::numeric_limits<double>::infinity();
    low_ = s < p_.lost_below ? low_ + 1 : 0;
    weak_ = s < p_.track_above ? weak_ + 1 : 0;
    good_ = s >= p_.track_above ? good_ + 1 : 0;
    if (low_ >= p_.frames)
        status_ = Status::Lost;
    else if (good_ >= p_.frames)
        status_ = Status::Tracking;
    else if (status_ == Status::Tracking && weak_ >= p_.frames)
        status_ = Status::Uncertain;
    return status_;
}

}  // namespace detail
}  // namespace ettrack
