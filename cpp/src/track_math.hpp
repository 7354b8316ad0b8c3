// Per-frame numeric steps of the tracker for one target, in double precision and in runtime/track_math.py's
// order of operations (docs/spec.md, "Init" and "Track step"). Pure functions, no state.
#pragma once

#include <cstdint>
#include <vector>

#include "ettrack/manifest.hpp"

namespace ettrack::detail {

struct Vec2 {
    double x = 0.0;
    double y = 0.0;
};

// NaN-propagating max / min, as numpy's maximum / minimum (std::max would drop a NaN).
double np_maximum(double a, double b);
double np_minimum(double a, double b);
// Python 3 round(): halves to even (np.round, np.rint).
double round_half_even(double x);
// The reference's python2round (round_half_away in track_math.py), written its way.
double round_half_away(double x);

// outer(hanning(S), hanning(S)), row-major (S*S).
std::vector<double> hann_window(int score_size);
// g_i = (i - floor(S/2)) * stride + search_size // 2, the pixel of cell i along either axis.
std::vector<double> score_grid(int score_size, int search_size, int stride);

double context_side(Vec2 size, double context);
std::int64_t template_side(Vec2 size, double context);
bool is_small_target(double w, double h, double frame_w, double frame_h, double ratio);

struct SearchGeometry {
    double scale = 0.0;     // search-crop pixels per frame pixel
    std::int64_t side = 0;  // search crop side in frame pixels
};
SearchGeometry search_geometry(Vec2 size, const TrackerConstants& p, int search_size);

struct StepOutcome {
    Vec2 center;
    Vec2 size;
    double score = 0.0;  // sigmoid score at the chosen cell (0 where the step was held)
    bool valid = true;   // false: non-finite, the previous state was held (track_math.hold_invalid)
};

// One target's track step from its maps: cls (S*S logits), reg (4*S*S, left/top/right/bottom planes).
StepOutcome track_step(const float* cls, const float* reg, int score_size, Vec2 center, Vec2 size,
                       double scale, const std::vector<double>& window, const std::vector<double>& grid,
                       int search_size, double frame_w, double frame_h, const TrackerConstants& p);

}  // namespace ettrack::detail
