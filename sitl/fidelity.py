"""How closely two flown tracks of the same planned path agree (the emulator's and a real SITL's).

All in a local frame (x east, y north, metres). A track is compared with the plan by its path
progress: each sample is projected onto the planned polyline, and the arc length there (made
monotone, so a sample that falls back behind a corner does not count twice) says how far along the
plan the vehicle was. Two tracks are then compared point by point at equal progress.

    progress_m(path, xy) -> arc length per sample
    distance_at_equal_progress(path, xy_a, xy_b) -> (rms_m, max_m)
    densified(xy) -> the track's polyline sampled every DENSE_M
    corner_cuts_m(path, xy) -> closest approach to each interior waypoint
    cross_track_m(path, xy) -> largest distance from the planned path
    leg_durations_s(path, t, xy) -> time between reaching consecutive waypoints
    airborne(alt_m, altitude_m) -> the samples from takeoff to touchdown
    total_duration_ratio(legs_a, legs_b) -> total time ratio over the legs both flew
"""
from __future__ import annotations

import numpy as np
from shapely import LineString, Point

STEP_M = 0.02  # progress grid for the track comparison
DENSE_M = 0.005  # a track is read as the polyline through its samples, at this spacing
REACHED_M = 0.05  # a waypoint counts as reached this close to its progress


def _segments(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    path = np.asarray(path, float)
    a, b = path[:-1], path[1:]
    lengths = np.linalg.norm(b - a, axis=1)
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    return a, b - a, starts


def waypoint_progress_m(path) -> np.ndarray:
    """Arc length of each planned waypoint, 0 at the start."""
    path = np.asarray(path, float)
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])


def progress_m(path, xy) -> np.ndarray:
    """Path progress of each sample: the arc length of its nearest point on the plan, never falling."""
    origin, direction, starts = _segments(path)
    xy = np.asarray(xy, float).reshape(-1, 2)
    length2 = np.maximum(np.einsum("ij,ij->i", direction, direction), 1e-12)
    # (samples, segments): the projection parameter on every segment, clipped to the segment
    rel = xy[:, None, :] - origin[None, :, :]
    u = np.clip(np.einsum("nsk,sk->ns", rel, direction) / length2, 0.0, 1.0)
    nearest = origin[None] + u[..., None] * direction[None]
    dist = np.linalg.norm(xy[:, None, :] - nearest, axis=2)
    best = np.argmin(dist, axis=1)
    along = starts[best] + u[np.arange(len(xy)), best] * np.sqrt(length2[best])
    return np.maximum.accumulate(along) if len(along) else along


def _at_progress(s: np.ndarray, xy: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The track's position where it first reached each progress of ``grid``."""
    s_unique, first = np.unique(s, return_index=True)
    x = np.interp(grid, s_unique, xy[first, 0])
    y = np.interp(grid, s_unique, xy[first, 1])
    return np.column_stack([x, y])


def densified(xy, step_m: float = DENSE_M) -> np.ndarray:
    """The track with points put in along each line between two samples, at most ``step_m`` apart:
    the same polyline, sampled finely enough that reading it at a progress does not depend on when
    its samples were taken."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    if len(xy) < 2:
        return xy
    gaps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    pieces = np.maximum(np.ceil(gaps / step_m).astype(int), 1)
    seg = np.repeat(np.arange(len(gaps)), pieces)
    frac = (np.arange(len(seg)) - np.repeat(np.cumsum(pieces) - pieces, pieces)) / pieces[seg]
    inner = xy[seg] + frac[:, None] * (xy[seg + 1] - xy[seg])
    return np.vstack([inner, xy[-1:]])


def distance_at_equal_progress(path, xy_a, xy_b, *, step_m: float = STEP_M) -> tuple[float, float]:
    """(RMS, max) distance between two tracks at equal path progress, over the progress both reached.

    Both tracks are read as polylines (``densified``): at a bend the progress stands still while
    the vehicle swings round outside the corner (every point there is nearest the corner), and read
    from the samples alone the grid's next progress fell on the straight line from the first sample
    of that stand to the first one past it, across the swing. How far that line ran from the swing
    depended on where the samples fell: paper case 8's max was 0.122 m at four of the five phases
    of the emulator's 10 Hz samples and 0.179 m at the fifth, for one and the same motion."""
    xy_a, xy_b = densified(xy_a), densified(xy_b)
    s_a, s_b = progress_m(path, xy_a), progress_m(path, xy_b)
    end = min(s_a[-1], s_b[-1])
    grid = np.arange(0.0, end + step_m / 2, step_m)
    gap = np.linalg.norm(_at_progress(s_a, xy_a, grid) - _at_progress(s_b, xy_b, grid), axis=1)
    return float(np.sqrt(np.mean(gap ** 2))), float(np.max(gap))


def corner_cuts_m(path, xy) -> np.ndarray:
    """Closest approach of the track (its polyline, ``densified``) to each interior waypoint (how far
    it cut the corner): from the samples alone a 10 Hz track at 1 m/s, 0.1 m between samples, read
    up to ~0.02 m further from a corner it passed 0.06 m from."""
    path, xy = np.asarray(path, float), densified(xy)
    return np.array([float(np.min(np.linalg.norm(xy - corner, axis=1))) for corner in path[1:-1]])


def cross_track_m(path, xy) -> float:
    """Largest distance of a sample from the planned polyline."""
    line = LineString(np.asarray(path, float))
    return float(max(line.distance(Point(p)) for p in np.asarray(xy, float)))


def leg_durations_s(path, t_s, xy, *, reached_m: float = REACHED_M) -> np.ndarray:
    """Seconds from reaching each waypoint's progress to reaching the next one's (NaN if never);
    the first leg starts when the vehicle leaves the start (takeoff and landing are not counted).
    A waypoint counts as reached ``reached_m`` short of it."""
    s = progress_m(path, xy)
    t_s = np.asarray(t_s, float)
    marks = waypoint_progress_m(path)
    departed = np.nonzero(s <= reached_m)[0]
    reached = [t_s[departed[-1]] if len(departed) else np.nan]
    for mark in marks[1:]:
        hit = np.nonzero(s >= mark - reached_m)[0]
        reached.append(t_s[hit[0]] if len(hit) else np.nan)
    return np.diff(np.array(reached))


def airborne(alt_m, altitude_m: float) -> slice:
    """The samples from takeoff to touchdown: the first to the last at or above half the mission
    altitude. On the ground a vehicle only sits, and PX4's first fixes after boot are metres off
    while its estimator converges, which says nothing of how it flies."""
    up = np.nonzero(np.asarray(alt_m, float) >= 0.5 * altitude_m)[0]
    return slice(int(up[0]), int(up[-1]) + 1) if len(up) else slice(0, 0)


def total_duration_ratio(legs_a, legs_b) -> float:
    """Total time of ``a`` over that of ``b``, over the legs both flew (NaN legs left out)."""
    legs_a, legs_b = np.asarray(legs_a, float), np.asarray(legs_b, float)
    both = np.isfinite(legs_a) & np.isfinite(legs_b)
    return float(np.sum(legs_a[both]) / np.sum(legs_b[both])) if np.any(both) else float("nan")
