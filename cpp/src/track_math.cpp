#include "track_math.hpp"

#include <cfenv>
#include <cmath>
#include <limits>

namespace ettrack::detail {

double np_maximum(double a, double b) {
    if (std::isnan(a) || std::isnan(b)) return std::numeric_limits<double>::quiet_NaN();
    return a >= b ? a : b;
}

double np_minimum(double a, double b) {
    if (std::isnan(a) || std::isnan(b)) return std::numeric_limits<double>::quiet_NaN();
    return a <= b ? a : b;
}

double round_half_even(double x) {
    // nearbyint rounds in the current mode; the default, FE_TONEAREST, is halves to even.
    return std::nearbyint(x);
}

double round_half_away(double x) {
    const double r = round_half_even(x);
    const bool half = (round_half_even(x + 1) - r) != 1;
    return half ? x + std::fabs(x) / x * 0.5 : r;
}

std::vector<double> hann_window(int score_size) {
    // numpy.hanning: n = arange(1 - M, M, 2); 0.5 + 0.5 * cos(pi * n / (M - 1)); then np.outer(h, h).
    const double m = score_size;
    std::vector<double> h(score_size, 1.0);
    if (score_size > 1) {
        for (int k = 0; k < score_size; ++k) {
            const double n = (1 - m) + 2.0 * k;
            h[k] = 0.5 + 0.5 * std::cos(M_PI * n / (m - 1));
        }
    }
    std::vector<double> w(static_cast<size_t>(score_size) * score_size);
    for (int r = 0; r < score_size; ++r)
        for (int c = 0; c < score_size; ++c) w[static_cast<size_t>(r) * score_size + c] = h[r] * h[c];
    return w;
}

std::vector<double> score_grid(int score_size, int search_size, int stride) {
    std::vector<double> g(score_size);
    const double mid = std::floor(static_cast<double>(score_size / 2));
    for (int i = 0; i < score_size; ++i) g[i] = (static_cast<double>(i) - mid) * stride + search_size / 2;
    return g;
}

double context_side(Vec2 size, double context) {
    const double total = size.x + size.y;
    const double wc = size.x + context * total;
    const double hc = size.y + context * total;
    return std::sqrt(wc * hc);
}

std::int64_t template_side(Vec2 size, double context) {
    return static_cast<std::int64_t>(round_half_even(context_side(size, context)));
}

bool is_small_target(double w, double h, double frame_w, double frame_h, double ratio) {
    return w * h / (frame_w * frame_h) < ratio;
}

SearchGeometry search_geometry(Vec2 size, const TrackerConstants& p, int search_size) {
    const double s_z = context_side(size, p.context_amount);
    const double scale = p.template_size / s_z;
    const double d_search = static_cast<double>(search_size - p.template_size) / 2;
    const double pad = d_search / scale;
    const double s_x = s_z + 2 * pad;
    return {scale, static_cast<std::int64_t>(round_half_away(s_x))};
}

namespace {

double sz(double w, double h) {
    const double pad = (w + h) * 0.5;
    return std::sqrt((w + pad) * (h + pad));
}

double change(double r) { return np_maximum(r, 1.0 / r); }

}  // namespace

StepOutcome track_step(const float* cls, const float* reg, int score_size, Vec2 center, Vec2 size,
                       double scale, const std::vector<double>& window, const std::vector<double>& grid,
                       int search_size, double frame_w, double frame_h, const TrackerConstants& p) {
    const int cells = score_size * score_size;
    const double tw = size.x * scale, th = size.y * scale;  // the current size in crop pixels
    const double t_sz = sz(tw, th);
    // select_peak: the first maximum of pscore in row-major order; np.argmax takes the first NaN if any.
    int best = 0;
    double best_v = -std::numeric_limits<double>::infinity();
    double best_score = 0.0, best_pen = 0.0, bx1 = 0.0, by1 = 0.0, bx2 = 0.0, by2 = 0.0;
    for (int i = 0; i < cells; ++i) {
        const double gx = grid[i % score_size], gy = grid[i / score_size];
        const double score = 1.0 / (1.0 + std::exp(-static_cast<double>(cls[i])));
        const double x1 = gx - static_cast<double>(reg[i]);
        const double y1 = gy - static_cast<double>(reg[cells + i]);
        const double x2 = gx + static_cast<double>(reg[2 * cells + i]);
        const double y2 = gy + static_cast<double>(reg[3 * cells + i]);
        const double pw = x2 - x1, ph = y2 - y1;
        const double s_c = change(sz(pw, ph) / t_sz);
        const double r_c = change((tw / th) / (pw / ph));
        const double penalty = std::exp(-(r_c * s_c - 1) * p.penalty_k);
        double pscore = penalty * score;
        pscore = pscore * (1 - p.window_influence) + window[i] * p.window_influence;
        const bool nan = std::isnan(pscore);
        if (i == 0 || nan || pscore > best_v) {
            best = i;
            best_v = pscore;
            best_score = score, best_pen = penalty, bx1 = x1, by1 = y1, bx2 = x2, by2 = y2;
            if (nan) break;
        }
    }
    (void)best;
    // update_state
    const int half = search_size / 2;
    const double diff_x = ((bx1 + bx2) / 2 - half) / scale;
    const double diff_y = ((by1 + by2) / 2 - half) / scale;
    const double pred_w = (bx2 - bx1) / scale;
    const double pred_h = (by2 - by1) / scale;
    const double ts_w = (size.x * scale) / scale, ts_h = (size.y * scale) / scale;
    const double rate = best_pen * best_score * p.lr;
    Vec2 c{center.x + diff_x, center.y + diff_y};
    const double res_w = pred_w * rate + (1 - rate) * ts_w;
    const double res_h = pred_h * rate + (1 - rate) * ts_h;
    Vec2 s{ts_w * (1 - rate) + rate * res_w, ts_h * (1 - rate) + rate * res_h};
    // clamp_state
    c.x = np_maximum(0.0, np_minimum(frame_w, c.x));
    c.y = np_maximum(0.0, np_minimum(frame_h, c.y));
    s.x = np_maximum(p.min_size, np_minimum(frame_w, s.x));
    s.y = np_maximum(p.min_size, np_minimum(frame_h, s.y));
    // hold_invalid
    const bool valid = std::isfinite(c.x) && std::isfinite(c.y) && std::isfinite(s.x) && std::isfinite(s.y) &&
                       std::isfinite(best_score);
    if (!valid) return {center, size, 0.0, false};
    return {c, s, best_score, true};
}

}  // namespace ettrack::detail
