#include "magnet.hpp"

#include <algorithm>
#include <array>
#include <cmath>

namespace magnet {
namespace {

constexpr double kQuarterTurn = 1.57079632679489661923;  // pi / 2

struct Vec {
    double x, y;
};

Vec operator+(Vec a, Vec b) { return {a.x + b.x, a.y + b.y}; }
Vec operator-(Vec a, Vec b) { return {a.x - b.x, a.y - b.y}; }
Vec operator*(double s, Vec a) { return {s * a.x, s * a.y}; }
double dot(Vec a, Vec b) { return a.x * b.x + a.y * b.y; }

// Corners of a square, counter-clockwise.
std::array<Vec, 4> corners(const Square& s) {
    const Vec c{s.x, s.y};
    const Vec ex = s.half * Vec{std::cos(s.angle), std::sin(s.angle)};
    const Vec ey = {-ex.y, ex.x};
    return {c + ex + ey, c - ex + ey, c - ex - ey, c + ex - ey};
}

double point_segment_distance(Vec p, Vec a, Vec b) {
    const Vec ab = b - a;
    const double t = std::clamp(dot(p - a, ab) / dot(ab, ab), 0.0, 1.0);
    const Vec d = p - (a + t * ab);
    return std::sqrt(dot(d, d));
}

// Separating-axis test: two convex quadrilaterals intersect unless some edge normal of either
// separates their projections.
bool intersect(const std::array<Vec, 4>& p, const std::array<Vec, 4>& q) {
    for (const auto* poly : {&p, &q}) {
        for (int k = 0; k < 4; ++k) {
            const Vec e = (*poly)[(k + 1) % 4] - (*poly)[k];
            const Vec n{-e.y, e.x};
            double p_lo = INFINITY, p_hi = -INFINITY, q_lo = INFINITY, q_hi = -INFINITY;
            for (int m = 0; m < 4; ++m) {
                p_lo = std::min(p_lo, dot(n, p[m]));
                p_hi = std::max(p_hi, dot(n, p[m]));
                q_lo = std::min(q_lo, dot(n, q[m]));
                q_hi = std::max(q_hi, dot(n, q[m]));
            }
            if (p_hi < q_lo || q_hi < p_lo) return false;
        }
    }
    return true;
}

// Length that a's edge [-half, half] shares with the span [lo, hi] along it; <= 0 where none.
double shared_length(double half, double lo, double hi) { return std::min(half, hi) - std::max(-half, lo); }

// Misalignment of b relative to a, folded into [-pi/4, pi/4] by the square's quarter-turn symmetry.
double relative_angle(double a, double b) {
    const double d = b - a;
    return d - kQuarterTurn * std::nearbyint(d / kQuarterTurn);
}

}  // namespace

double square_distance(const Square& a, const Square& b) {
    const auto p = corners(a);
    const auto q = corners(b);
    if (intersect(p, q)) return 0.0;
    // Disjoint convex polygons: the closest pair always involves a corner of one of them.
    double best = INFINITY;
    for (int k = 0; k < 4; ++k) {
        for (int m = 0; m < 4; ++m) {
            best = std::min(best, point_segment_distance(p[k], q[m], q[(m + 1) % 4]));
            best = std::min(best, point_segment_distance(q[k], p[m], p[(m + 1) % 4]));
        }
    }
    return best;
}

std::vector<Connection> find_connections(const std::vector<Square>& squares, const Tolerances& tol) {
    std::vector<Connection> out;
    const int n = static_cast<int>(squares.size());
    for (int i = 0; i < n; ++i) {
        const Square& a = squares[i];
        const double ca = std::cos(a.angle), sa = std::sin(a.angle);
        for (int j = i + 1; j < n; ++j) {
            const Square& b = squares[j];
            const double delta = relative_angle(a.angle, b.angle);
            if (std::abs(delta) > tol.angle) continue;

            // b's centre in a's frame; the facing edge of a is the one b's centre lies beyond.
            const Vec d{b.x - a.x, b.y - a.y};
            const Vec local{ca * d.x + sa * d.y, -sa * d.x + ca * d.y};
            const bool along_x = std::abs(local.x) >= std::abs(local.y);
            const double side = (along_x ? local.x : local.y) >= 0.0 ? 1.0 : -1.0;
            const Vec normal = along_x ? Vec{side, 0.0} : Vec{0.0, side};  // a's facing edge
            const Vec tangent{-normal.y, normal.x};

            // Centres closer than the two half sizes (less the gap) mean b has sunk into a.
            if (dot(local, normal) < a.half + b.half - tol.gap) continue;
            const double gap = square_distance(a, b);
            if (gap > tol.gap) continue;

            // b's facing edge: its outward normal is -normal turned by delta.
            const double cd = std::cos(delta), sd = std::sin(delta);
            const Vec nb{-(cd * normal.x - sd * normal.y), -(sd * normal.x + cd * normal.y)};
            const Vec tb{-nb.y, nb.x};
            const Vec mid = local + b.half * nb;
            const double t0 = dot(mid - b.half * tb, tangent);
            const double t1 = dot(mid + b.half * tb, tangent);
            const double shared = shared_length(a.half, std::min(t0, t1), std::max(t0, t1));
            if (shared <= 0.0) continue;  // corners meeting share no edge, whatever min_overlap
            const double overlap = shared / (2.0 * std::min(a.half, b.half));
            if (overlap < tol.min_overlap) continue;

            // Snap: turn b parallel to a and slide it along the normal until the edges meet. The
            // turn moves b's edge along a's by up to b.half * (|sin delta| + 1 - cos delta), so with a
            // small min_overlap and a large misalignment the snapped edges could share nothing (meet
            // corner to corner, or miss): such a pair stays apart, and every snap ends flush.
            const double slide = dot(local, tangent);
            if (shared_length(a.half, slide - b.half, slide + b.half) <= 0.0) continue;
            const Vec snapped_local = (a.half + b.half) * normal + slide * tangent;
            const Vec snapped{a.x + ca * snapped_local.x - sa * snapped_local.y,
                              a.y + sa * snapped_local.x + ca * snapped_local.y};
            out.push_back({i, j, snapped.x, snapped.y, b.angle - delta, gap, overlap});
        }
    }
    return out;
}

}  // namespace magnet
