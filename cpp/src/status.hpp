// The lost-target signal for one target: a Schmitt trigger over the score with a run length (runtime/status.py).
#pragma once

#include "ettrack/tracker.hpp"

namespace ettrack::detail {

class StatusFilter {
public:
    explicit StatusFilter(const StatusParams& params) : p_(params) {}

    Status status() const { return status_; }

    Status update(double score);

private:
    StatusParams p_;
    Status status_ = Status::Tracking;
    int low_ = 0;   // updates in a row below lost_below
    int weak_ = 0;  // updates in a row below track_above
    int good_ = 0;  // updates in a row at or above track_above
};

}  // namespace ettrack::detail
