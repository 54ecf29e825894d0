"""Array type aliases shared by every package: ``F64`` is an array of float64, and so on.

Shapes, units and frames go in the docstrings of what takes or returns them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
I32 = NDArray[np.int32]
I64 = NDArray[np.int64]
U8 = NDArray[np.uint8]
Bool = NDArray[np.bool_]
