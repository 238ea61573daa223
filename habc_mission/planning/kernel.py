"""The one way the planner compiles a function with numba (problem, exact and roadmap kernels)."""
from __future__ import annotations

import numba


def kernel(function=None, *, inline: bool = False):
    """``numba.njit`` with numba's on-disk cache (``__pycache__`` next to this file, or the user's
    cache directory when that is not writable, as for a package installed by another user), so
    only the first use after an install or an edit compiles (~6 s); where numba finds no writable
    place at all (it raises RuntimeError "cannot cache function"), without the cache: the kernels
    then compile once per process. ``inline``: numba inlines the function into its callers, for
    the helpers called once per scored move (_move_one, _sampled_one, _capsules_crossing,
    _grid_cells): a call passing a score of arrays cost more than the move's arithmetic (inlined,
    the LAHC kernel takes ~0.7x the time on the paper map, the ABC cycle ~0.8x; _crossing_one
    stays a call: inlining it too took about three times the compile time for a few per cent more)."""
    if function is None:
        return lambda f: kernel(f, inline=inline)
    options = {"nogil": True, "inline": "always" if inline else "never"}
    try:
        return numba.njit(cache=True, **options)(function)
    except RuntimeError:
        return numba.njit(**options)(function)
