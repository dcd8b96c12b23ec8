// Magnetic attachment between oriented squares: which pairs of blocks snap together.
//
// Used by coil's Magnetic Blocks environment (COIL, AAAI-24, "Experiments / Environments"):
// "When the agent moves a held object close enough to another object such that the two objects
// become parallel, they will be connected by magnetic force." Pure geometry: no Box2D, no Python.
#pragma once

#include <cstddef>
#include <vector>

namespace magnet {

// One oriented square: centre (x, y), rotation angle (radians) and half the side length.
struct Square {
    double x, y, angle, half;
};

// When two squares count as touching edge to edge.
struct Tolerances {
    double angle;        // largest misalignment of the facing edges, radians, in [0, pi/4]
    double gap;          // largest distance between the squares, world units, >= 0
    double min_overlap;  // smallest shared length of the facing edges, as a fraction of the
                         // shorter edge, in [0, 1]; some length is always needed (0 included),
                         // both as the edges are and once snapped
};

// A pair (i, j), i < j, whose facing edges qualify, and the pose that puts j flush against i.
struct Connection {
    int i, j;
    double x, y, angle;  // snapped pose of square j: parallel to i, touching i's facing edge
    double gap;          // Euclidean distance between the two squares (0 when they intersect)
    double overlap;      // shared length of the facing edges over the shorter edge length
};

// The shortest distance between two squares, 0 when they intersect.
double square_distance(const Square& a, const Square& b);

// Every qualifying pair among `squares`, ordered by (i, j).
std::vector<Connection> find_connections(const std::vector<Square>& squares, const Tolerances& tol);

}  // namespace magnet
