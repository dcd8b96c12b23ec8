"""Type stub for the compiled magnetic-attachment kernel (cpp/bindings.cpp)."""

import numpy as np
import numpy.typing as npt

def find_connections(
    squares: npt.NDArray[np.float64],
    angle_tol: float,
    gap_tol: float,
    min_overlap: float,
) -> tuple[
    npt.NDArray[np.int64],
    npt.NDArray[np.float64],
    npt.NDArray[np.float64],
    npt.NDArray[np.float64],
]: ...
def square_distance(pair: npt.NDArray[np.float64]) -> float: ...
