#include "status.hpp"

#include <cmath>
#include <limits>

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
