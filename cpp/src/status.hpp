// The lost-target signal for one target: a Schmitt trigger over the score with a run length (runtime/status.py).
#pragma once

#include <string>
#include <vector>

#include "ettrack/tracker.hpp"

namespace ettrack::detail {

// The quantities a status record may name (common/params.py STATUS_QUANTITIES); this runtime computes "score" only.
const std::vector<std::string>& status_quantities();

// What is wrong with thresholds for `quantity`, as StatusParams.__post_init__ says it; empty when nothing is.
// Finite lost_below <= track_above (within [0, 1] for the bounded quantities: score, p_max, p_margin), frames >= 1.
std::string status_problem(const StatusParams& p, const std::string& quantity = "score");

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
