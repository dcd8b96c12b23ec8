// pybind11 binding of the magnetic-attachment kernel as the private module coil._magnet.
// Every argument is checked here, so malformed input raises ValueError instead of crashing.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cmath>
#include <string>
#include <vector>

#include "magnet.hpp"

namespace py = pybind11;

namespace {

std::vector<magnet::Square> read_squares(const py::array& arr, const char* name) {
    if (!arr.dtype().is(py::dtype::of<double>())) {
        throw py::value_error(std::string(name) + " must have dtype float64, got " +
                              std::string(py::str(arr.dtype())));
    }
    if (arr.ndim() != 2 || arr.shape(1) != 4) {
        throw py::value_error(std::string(name) +
                              " must have shape (N, 4) with columns x, y, angle, half_size");
    }
    const auto a = arr.unchecked<double, 2>();
    std::vector<magnet::Square> out;
    out.reserve(static_cast<size_t>(a.shape(0)));
    for (py::ssize_t k = 0; k < a.shape(0); ++k) {
        const magnet::Square s{a(k, 0), a(k, 1), a(k, 2), a(k, 3)};
        if (!std::isfinite(s.x) || !std::isfinite(s.y) || !std::isfinite(s.angle) ||
            !std::isfinite(s.half)) {
            throw py::value_error(std::string(name) + " row " + std::to_string(k) +
                                  " is not finite (NaN or inf)");
        }
        if (s.half <= 0.0) {
            throw py::value_error(std::string(name) + " row " + std::to_string(k) +
                                  ": half_size must be > 0");
        }
        out.push_back(s);
    }
    return out;
}

void check_range(double v, double lo, double hi, const char* name) {
    if (!std::isfinite(v) || v < lo || v > hi) {
        throw py::value_error(std::string(name) + " must be a finite number in [" +
                              std::to_string(lo) + ", " + std::to_string(hi) + "], got " +
                              std::to_string(v));
    }
}

py::tuple find_connections(const py::array& squares, double angle_tol, double gap_tol,
                           double min_overlap) {
    check_range(angle_tol, 0.0, M_PI / 4.0, "angle_tol");
    check_range(gap_tol, 0.0, INFINITY, "gap_tol");
    check_range(min_overlap, 0.0, 1.0, "min_overlap");
    const auto sq = read_squares(squares, "squares");

    std::vector<magnet::Connection> found;
    {
        py::gil_scoped_release release;
        found = magnet::find_connections(sq, {angle_tol, gap_tol, min_overlap});
    }
    const auto m = static_cast<py::ssize_t>(found.size());
    py::array_t<int64_t> pairs({m, py::ssize_t{2}});
    py::array_t<double> poses({m, py::ssize_t{3}});
    py::array_t<double> gaps(m), overlaps(m);
    auto p = pairs.mutable_unchecked<2>();
    auto q = poses.mutable_unchecked<2>();
    auto g = gaps.mutable_unchecked<1>();
    auto o = overlaps.mutable_unchecked<1>();
    for (py::ssize_t k = 0; k < m; ++k) {
        const auto& c = found[static_cast<size_t>(k)];
        p(k, 0) = c.i;
        p(k, 1) = c.j;
        q(k, 0) = c.x;
        q(k, 1) = c.y;
        q(k, 2) = c.angle;
        g(k) = c.gap;
        o(k) = c.overlap;
    }
    return py::make_tuple(pairs, poses, gaps, overlaps);
}

double square_distance(const py::array& pair) {
    const auto sq = read_squares(pair, "pair");
    if (sq.size() != 2) throw py::value_error("pair must have shape (2, 4)");
    return magnet::square_distance(sq[0], sq[1]);
}

}  // namespace

PYBIND11_MODULE(_magnet, m) {
    m.doc() = "Magnetic attachment between oriented squares (the C++ kernel of Magnetic Blocks).";
    m.def("find_connections", &find_connections, py::arg("squares"), py::arg("angle_tol"),
          py::arg("gap_tol"), py::arg("min_overlap"),
          "Pairs (i, j), i < j, whose facing edges are parallel within angle_tol, at most gap_tol "
          "apart and share at least min_overlap of the shorter edge. squares: float64 (N, 4) of "
          "x, y, angle, half_size. Returns (pairs int64 (M, 2), snapped pose of j float64 (M, 3), "
          "gap (M,), overlap (M,)).");
    m.def("square_distance", &square_distance, py::arg("pair"),
          "Shortest distance between two squares given as float64 (2, 4); 0 when they intersect.");
}
