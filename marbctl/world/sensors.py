"""The sensor model of docs/spec.md §3: seven cones, the closest wall or robot in each, d(x).

The geometry is written once, as numba functions that the compiled kernel calls inside its cycle
loop and that :func:`sense` calls from Python, so both always give the same readings. The exact
formulas (and the order of floating-point operations that makes them reproducible elsewhere) are
in docs/model.md, "The engine".
"""

from __future__ import annotations

import importlib
import math
import sys
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numba import njit

from marbctl.world.field import Field

# numba's support modules that look for an optional package on import, and the package.
_HIDDEN_FROM_NUMBA = {"numba.np.arraymath": "scipy.linalg", "numba.core.typing.cffi_utils": "cffi"}


def _load_numba_lean() -> None:
    """Import numba's numpy and cffi support with scipy.linalg and cffi hidden, so that it loads
    neither.

    numba loads both with the first compiled function (cached or not): its numpy support looks
    for a BLAS by importing scipy.linalg, a third of a second of a worker's start, and its cffi
    support imports cffi and builds a C parser, 30-50 ms. The sensor model and the kernel use no
    linear algebra and no cffi function, so numba may as well find neither; both stay importable
    for everything after (the report's statistics, pymunk's reference world). A package already
    loaded is not hidden, and nothing is saved for it.
    """
    for support, package in _HIDDEN_FROM_NUMBA.items():
        if package in sys.modules or support in sys.modules:
            continue
        sys.modules[package] = None  # type: ignore[assignment]
        try:
            importlib.import_module(support)
        finally:
            del sys.modules[package]


_load_numba_lean()


#: Radius of a robot's disc body, mm (docs/spec.md §3, ``body = "disc"``): the default of the
#: ``body_radius`` setting, the disc inscribed in the Jasmine's 26 x 26 mm square.
ROBOT_RADIUS_MM = 13.0
#: Distance of the sensors from the robot's centre, the ``r`` of d(x), mm.
SENSOR_OFFSET_MM = 13.0
#: Objects at this distance or farther read 0 under every formula (d(x) < 1 beyond 300 mm), so
#: they are never examined; also the length of every ray in rays mode, mm.
MAX_RANGE_MM = 320.0
#: Degrees to radians, the one constant both engines multiply headings by.
DEG = math.pi / 180.0

#: Cone axes relative to the heading for sensors 1..7, degrees counter-clockwise.
CONE_CENTRES_DEG = np.array([0.0, 0.0, 60.0, 120.0, 180.0, 240.0, 300.0])
#: Half opening angles of the cones, degrees (sensor 1: 20° opening, the others 60°).
CONE_HALF_WIDTHS_DEG = np.array([10.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0])
#: The ``b`` of d(x) per sensor: sensor 1 reaches farther.
CONE_B = np.array([0.75, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
#: The ``a`` of d(x) for walls and robots (their reflectivity).
A_WALL = 1.0
A_ROBOT = 2.0

SENSORS = 7
#: The bit set of all seven sensors (bit k - 1 for h_k), for sense_robot's mask.
ALL_SENSORS = (1 << SENSORS) - 1
#: The eight distinct cone edges, degrees from the heading: sensors 2..7 share their edges at
#: -30, 30, ..., 270; sensor 1's are -10 and 10.
EDGE_OFFSETS_DEG = np.array([-30.0, 30.0, 90.0, 150.0, 210.0, 270.0, -10.0, 10.0])
# Each sensor's right (clockwise) and left edge, as indices into EDGE_OFFSETS_DEG.
_RIGHT = np.array([6, 0, 1, 2, 3, 4, 5])
_LEFT = np.array([7, 1, 2, 3, 4, 5, 0])


class SensorSettings(Protocol):
    """The readings of the sensor model a caller chooses (the run's settings have them all)."""

    @property
    def sensor_mode(self) -> str: ...
    @property
    def sensor_rays(self) -> int: ...
    @property
    def sensor_formula(self) -> str: ...
    @property
    def body_radius(self) -> float: ...
    @property
    def robot_sensing(self) -> str: ...


@dataclass(frozen=True)
class SensorModel:
    """A choice of the sensor model's readings; the defaults are the run settings' defaults.

    Attributes:
        sensor_mode: "cone" (exact cones) or "rays" (a fan of rays per cone).
        sensor_rays: rays per cone in rays mode, edges included.
        sensor_formula: "product" (x·a·b) or "printed" (x − a·b).
        body_radius: the robots' disc radius, mm.
        robot_sensing: "body" (any part of a disc in a cone) or "centre" (its centre).
    """

    sensor_mode: str = "cone"
    sensor_rays: int = 9
    sensor_formula: str = "product"
    body_radius: float = ROBOT_RADIUS_MM
    robot_sensing: str = "body"


_DEFAULTS = SensorModel()
_RANGE2 = MAX_RANGE_MM * MAX_RANGE_MM
_FAR = MAX_RANGE_MM + 1.0


def _reading(x: float, a: float, b: float, printed: bool) -> int:
    if printed:
        e = (SENSOR_OFFSET_MM - (x - a * b)) / 150.0
    else:
        e = (SENSOR_OFFSET_MM - x * a * b) / 150.0
    return max(0, min(255, math.floor(255.0 * math.pow(51.0, e))))


def _zero_distances() -> np.ndarray:
    # zero[f, k, s]: from this distance on, an object of kind k (0 wall, 1 robot) reads 0 on
    # sensor s under formula f (0 product, 1 printed). d(x) < 1 iff the exponent is below
    # -log_51(255); the small margin keeps the bound on the safe side of rounding, and the check
    # below proves it (d is monotone in x).
    span = SENSOR_OFFSET_MM + 150.0 * math.log(255.0) / math.log(51.0)
    zero = np.empty((2, 2, SENSORS))
    for k, a in enumerate((A_WALL, A_ROBOT)):
        for s in range(SENSORS):
            b = float(CONE_B[s])
            for f, x in enumerate((span / (a * b), span + a * b)):
                x += 1e-6
                if _reading(x, a, b, f == 1) != 0 or _reading(x - 1e-3, a, b, f == 1) == 0:
                    raise AssertionError(f"zero bound {x} of sensor {s + 1} is not tight")
                zero[f, k, s] = x
    return zero


_ZERO_AT = _zero_distances()


def ray_angles(settings: SensorSettings | None = None) -> np.ndarray:
    """The ray offsets of rays mode, relative to the heading.

    Args:
        settings: the run's settings (``sensor_rays`` rays per cone); default settings if None.

    Returns:
        (7, sensor_rays) float64, degrees counter-clockwise from the heading; each row spreads
        evenly from the cone's right edge to its left edge, both included.
    """
    n = (settings or _DEFAULTS).sensor_rays
    k = np.arange(n, dtype=np.float64)
    low = CONE_CENTRES_DEG - CONE_HALF_WIDTHS_DEG
    return low[:, None] + (2.0 * CONE_HALF_WIDTHS_DEG)[:, None] * k[None, :] / (n - 1)


def offset_vectors(offsets_deg: np.ndarray) -> np.ndarray:
    """The (cos, sin) of offsets, the constants a heading vector is rotated by.

    Args:
        offsets_deg: any shape, degrees.

    Returns:
        offsets_deg.shape + (2,) float64.
    """
    flat = np.asarray(offsets_deg, dtype=np.float64).ravel()
    out = np.empty((flat.size, 2))
    for i, o in enumerate(flat):
        out[i, 0] = math.cos(float(o) * DEG)
        out[i, 1] = math.sin(float(o) * DEG)
    return out.reshape(np.shape(offsets_deg) + (2,))


def cone_edges() -> np.ndarray:
    """The (cos, sin) of the eight distinct cone edge offsets EDGE_OFFSETS_DEG, shape (8, 2)."""
    return offset_vectors(EDGE_OFFSETS_DEG)


def ray_directions(heading_deg: float, settings: SensorSettings | None = None) -> np.ndarray:
    """Unit direction of every ray of a robot with this heading, as both engines compute it.

    Args:
        heading_deg: the robot's heading, degrees counter-clockwise from +x.
        settings: the run's settings (``sensor_rays``); default settings if None.

    Returns:
        (7, sensor_rays, 2) float64 unit vectors in field coordinates.
    """
    cs = offset_vectors(ray_angles(settings))
    ch = math.cos(heading_deg * DEG)
    sh = math.sin(heading_deg * DEG)
    out = np.empty_like(cs)
    _rotate_all(ch, sh, cs, out)
    return out


@njit(cache=True)
def _rotate_all(ch: float, sh: float, cs: np.ndarray, out: np.ndarray) -> None:
    for s in range(cs.shape[0]):
        for k in range(cs.shape[1]):
            co = cs[s, k, 0]
            so = cs[s, k, 1]
            out[s, k, 0] = ch * co - sh * so
            out[s, k, 1] = sh * co + ch * so


@njit(cache=True)
def sensor_value(x: float, a: float, b: float, printed: bool) -> int:
    """d(x) of docs/spec.md §3, clamped to 0..255.

    Args:
        x: distance from the robot's centre to the closest point, mm (inf: nothing seen).
        a: 1 for a wall, 2 for a robot.
        b: 0.75 for sensor 1, 1 for sensors 2..7.
        printed: use the paper's printed ``x - a·b`` instead of the product ``x·a·b``.

    Returns:
        The reading, 0..255.
    """
    if x >= MAX_RANGE_MM:
        return 0
    if printed:
        e = (SENSOR_OFFSET_MM - (x - a * b)) / 150.0
    else:
        e = (SENSOR_OFFSET_MM - x * a * b) / 150.0
    v = math.floor(255.0 * math.pow(51.0, e))
    if v > 255:
        return 255
    if v < 0:
        return 0
    return int(v)


@njit(cache=True)
def segment_distance2(px: float, py: float, x1: float, y1: float, x2: float, y2: float) -> float:
    """Squared distance from point (px, py) to the segment (x1, y1)-(x2, y2), mm²."""
    dx = x2 - x1
    dy = y2 - y1
    t = ((px - x1) * dx + (py - y1) * dy) / (dx * dx + dy * dy)
    if t < 0.0:
        t = 0.0
    elif t > 1.0:
        t = 1.0
    qx = x1 + t * dx
    qy = y1 + t * dy
    return (px - qx) * (px - qx) + (py - qy) * (py - qy)


@njit(cache=True)
def ray_segment_distance(ax: float, ay: float, dx: float, dy: float, ux: float, uy: float) -> float:
    """Hit distance of a ray from the origin along unit (ux, uy), length MAX_RANGE_MM.

    Args:
        ax, ay: segment start relative to the ray's origin, mm.
        dx, dy: segment end minus start, mm.
        ux, uy: the ray's unit direction.

    Returns:
        The distance to the hit, mm, or inf if the ray misses.
    """
    den = ux * dy - uy * dx
    if den == 0.0:
        return np.inf
    t = (ax * dy - ay * dx) / den
    s = (ax * uy - ay * ux) / den
    if s < 0.0 or s > 1.0 or t < 0.0 or t > MAX_RANGE_MM:
        return np.inf
    return t


@njit(cache=True)
def ray_disc_distance(cx: float, cy: float, ux: float, uy: float, r2: float) -> float:
    """Hit distance of a ray from the origin along (ux, uy) with a robot disc centred at (cx, cy)
    of squared radius r2 (mm²).

    Returns:
        The distance to the first hit, mm, or inf if the ray misses within MAX_RANGE_MM.
    """
    p = ux * cx + uy * cy
    h = ux * cy - uy * cx
    if h * h > r2:
        return np.inf
    t = p - math.sqrt(r2 - h * h)
    if t < 0.0 or t > MAX_RANGE_MM:
        return np.inf
    return t


# Rows of sense_robot's work array (7 sensors or 8 edges wide).
_DIST, _KIND, _LIMIT, _EX, _EY, _CA, _CB, _ROOT = range(8)


@njit(cache=True)
def sense_robot(
    i: int,
    poses: np.ndarray,
    ch: np.ndarray,
    sh: np.ndarray,
    segments: np.ndarray,
    edges: np.ndarray,
    rays: np.ndarray,
    use_rays: bool,
    printed: bool,
    radius: float,
    centre_only: bool,
    mask: int,
    work: np.ndarray,
    ray_work: np.ndarray,
    out: np.ndarray,
) -> float:
    """The readings of robot ``i`` in the world of all ``poses``, for the sensors in ``mask``.

    Walls come first, then robots; a robot is examined for a cone only where it could change the
    reading (closer than the cone's wall and, where that wall reads 0, closer than the distance
    at which a robot reads 0), which keeps the cost down to the few robots close by. Written
    without array slices: a slice costs reference counting in the innermost loops.

    Args:
        i: the robot.
        poses: (robots, 3) x mm, y mm, heading degrees.
        ch, sh: (robots,) cos and sin of each heading.
        segments: (n, 4) wall segments, mm.
        edges: (8, 2) cos/sin of the eight distinct cone edge offsets (EDGE_OFFSETS_DEG).
        rays: (7, n_rays, 2) cos/sin of the ray offsets (rays mode).
        use_rays: rays mode instead of exact cones.
        printed: the printed formula.
        radius: the robots' body radius, mm.
        centre_only: a cone sees another robot only if its centre lies in the cone
            (``robot_sensing = "centre"``; exact cones only), not wherever part of its disc does.
        mask: the sensors to read, bit k - 1 for h_k (ALL_SENSORS: all seven). Each reading is
            the same whichever others are read with it.
        work: (8, 8) float64 work space.
        ray_work: (2, 7 * n_rays) float64 work space (rays mode).
        out: (robots, 7) integer readings; row i receives robot i's, 0..255, in the columns of
            ``mask``.

    Returns:
        The bound of these readings, mm: no robot whose disc lies wholly farther from robot
        ``i``'s centre can change them (the largest distance up to which a robot is examined).
    """
    # The cone edges the sensors in the mask are bounded by.
    edge_mask = 0
    for s in range(SENSORS):
        if mask >> s & 1:
            edge_mask |= (1 << _RIGHT[s]) | (1 << _LEFT[s])
    px = poses[i, 0]
    py = poses[i, 1]
    hx = ch[i]
    hy = sh[i]
    f = 1 if printed else 0
    nr = rays.shape[1]
    for e in range(8):
        work[_EX, e] = hx * edges[e, 0] - hy * edges[e, 1]
        work[_EY, e] = hy * edges[e, 0] + hx * edges[e, 1]
    if use_rays:
        for s in range(SENSORS):
            for r in range(nr):
                ray_work[0, s * nr + r] = hx * rays[s, r, 0] - hy * rays[s, r, 1]
                ray_work[1, s * nr + r] = hy * rays[s, r, 0] + hx * rays[s, r, 1]
    for s in range(SENSORS):
        work[_DIST, s] = np.inf
        work[_KIND, s] = A_WALL
    for k in range(segments.shape[0]):
        x1 = segments[k, 0]
        y1 = segments[k, 1]
        x2 = segments[k, 2]
        y2 = segments[k, 3]
        # Most walls are far: a bounding-box test (with a millimetre to spare against rounding)
        # skips them without the division of the exact distance.
        if (
            px < min(x1, x2) - _FAR
            or px > max(x1, x2) + _FAR
            or py < min(y1, y2) - _FAR
            or py > max(y1, y2) + _FAR
        ):
            continue
        # The closest point of the whole segment: a lower bound for every cone, and the cone's
        # answer wherever it lies inside the cone.
        dx = x2 - x1
        dy = y2 - y1
        t_free = ((px - x1) * dx + (py - y1) * dy) / (dx * dx + dy * dy)
        t_near = min(max(t_free, 0.0), 1.0)
        qx = x1 + t_near * dx
        qy = y1 + t_near * dy
        lower2 = (px - qx) * (px - qx) + (py - qy) * (py - qy)
        if lower2 >= _RANGE2:
            continue
        lower = math.sqrt(lower2)
        ax = x1 - px
        ay = y1 - py
        if use_rays:
            for s in range(SENSORS):
                if not mask >> s & 1 or lower >= work[_DIST, s]:
                    continue
                for r in range(nr):
                    t = ray_segment_distance(
                        ax, ay, dx, dy, ray_work[0, s * nr + r], ray_work[1, s * nr + r]
                    )
                    if t < work[_DIST, s]:
                        work[_DIST, s] = t
            continue
        bx = x2 - px
        by = y2 - py
        for e in range(8):
            if not edge_mask >> e & 1:
                continue
            fa = work[_EX, e] * ay - work[_EY, e] * ax
            fb = work[_EX, e] * by - work[_EY, e] * bx
            work[_CA, e] = fa
            work[_CB, e] = fb
            # Where the segment crosses the edge's line (needed only if it does).
            if fa != fb and min(fa, fb) <= 0.0 <= max(fa, fb):
                work[_ROOT, e] = fa / (fa - fb)
        for s in range(SENSORS):
            if not mask >> s & 1 or lower >= work[_DIST, s]:
                continue
            r1 = _RIGHT[s]
            l1 = _LEFT[s]
            fa = work[_CA, r1]
            fb = work[_CB, r1]
            ga = work[_CA, l1]
            gb = work[_CB, l1]
            # Inside the wedge: cross(u1, q) >= 0 and cross(u2, q) <= 0.
            if (fa < 0.0 and fb < 0.0) or (ga > 0.0 and gb > 0.0):
                continue
            t0 = 0.0
            t1 = 1.0
            if fa < 0.0:
                t0 = work[_ROOT, r1]
            elif fb < 0.0:
                t1 = work[_ROOT, r1]
            if ga > 0.0:
                t0 = max(t0, work[_ROOT, l1])
            elif gb > 0.0:
                t1 = min(t1, work[_ROOT, l1])
            if t0 > t1:
                continue
            t = min(max(t_free, t0), t1)
            if t == t_near:
                d = lower
            else:
                qx = x1 + t * dx
                qy = y1 + t * dy
                d = math.sqrt((px - qx) * (px - qx) + (py - qy) * (py - qy))
            if d < work[_DIST, s]:
                work[_DIST, s] = d
    reach = 0.0
    for s in range(SENSORS):
        if not mask >> s & 1:
            continue
        dw = work[_DIST, s]
        lim = dw if dw < _ZERO_AT[f, 0, s] else min(dw, _ZERO_AT[f, 1, s])
        work[_LIMIT, s] = lim
        if lim > reach:
            reach = lim
    r2 = radius * radius
    reach2 = (reach + radius) * (reach + radius)
    for j in range(poses.shape[0]):
        if j == i:
            continue
        cx = poses[j, 0] - px
        cy = poses[j, 1] - py
        d2 = cx * cx + cy * cy
        if d2 >= reach2:
            continue
        lower = math.sqrt(d2) - radius
        if use_rays:
            for s in range(SENSORS):
                if not mask >> s & 1 or lower >= work[_LIMIT, s] or lower >= work[_DIST, s]:
                    continue
                for r in range(nr):
                    t = ray_disc_distance(
                        cx, cy, ray_work[0, s * nr + r], ray_work[1, s * nr + r], r2
                    )
                    if t < work[_DIST, s]:
                        work[_DIST, s] = t
                        work[_KIND, s] = A_ROBOT
            continue
        for e in range(8):
            if edge_mask >> e & 1:
                work[_CA, e] = work[_EX, e] * cy - work[_EY, e] * cx
        for s in range(SENSORS):
            if not mask >> s & 1 or lower >= work[_LIMIT, s] or lower >= work[_DIST, s]:
                continue
            r1 = _RIGHT[s]
            l1 = _LEFT[s]
            if work[_CA, r1] >= 0.0 and work[_CA, l1] <= 0.0:
                d = lower
            elif centre_only:
                continue
            else:
                d = np.inf
                h = work[_CA, r1]
                p = work[_EX, r1] * cx + work[_EY, r1] * cy
                if p > 0.0 and h * h <= r2:
                    d = p - math.sqrt(r2 - h * h)
                h = work[_CA, l1]
                p = work[_EX, l1] * cx + work[_EY, l1] * cy
                if p > 0.0 and h * h <= r2:
                    t = p - math.sqrt(r2 - h * h)
                    if t < d:
                        d = t
            if d < work[_DIST, s]:
                work[_DIST, s] = d
                work[_KIND, s] = A_ROBOT
    for s in range(SENSORS):
        if not mask >> s & 1:
            continue
        d = work[_DIST, s]
        a = work[_KIND, s]
        if d >= _ZERO_AT[f, 0 if a == A_WALL else 1, s]:
            out[i, s] = 0
        else:
            out[i, s] = sensor_value(d, a, CONE_B[s], printed)
    return reach


@njit(cache=True)
def heading_vectors(poses: np.ndarray, ch: np.ndarray, sh: np.ndarray) -> None:
    """Fill ch, sh (robots,) with cos and sin of each pose's heading."""
    for i in range(poses.shape[0]):
        ch[i] = math.cos(poses[i, 2] * DEG)
        sh[i] = math.sin(poses[i, 2] * DEG)


@njit(cache=True)
def sense_all(
    poses: np.ndarray,
    segments: np.ndarray,
    edges: np.ndarray,
    rays: np.ndarray,
    use_rays: bool,
    printed: bool,
    radius: float,
    centre_only: bool,
    out: np.ndarray,
) -> None:
    """Readings of every robot, out (robots, 7) integer (arguments as for sense_robot)."""
    n = poses.shape[0]
    ch = np.empty(n)
    sh = np.empty(n)
    heading_vectors(poses, ch, sh)
    work = np.empty((8, 8))
    ray_work = np.empty((2, SENSORS * rays.shape[1]))
    for i in range(n):
        sense_robot(
            i,
            poses,
            ch,
            sh,
            segments,
            edges,
            rays,
            use_rays,
            printed,
            radius,
            centre_only,
            ALL_SENSORS,
            work,
            ray_work,
            out,
        )


def sensor_tables(settings: SensorSettings) -> tuple[np.ndarray, np.ndarray]:
    """The constant direction tables of the sensor model for these settings.

    Returns:
        edges (8, 2) and rays (7, sensor_rays, 2): cos/sin of the cone edge and ray offsets.
    """
    return cone_edges(), offset_vectors(ray_angles(settings))


def sense(
    field: Field,
    poses: np.ndarray | list[tuple[float, float, float]],
    settings: SensorSettings | None = None,
) -> list[tuple[int, ...]]:
    """The sensor readings h1..h7 of every robot of a swarm.

    Args:
        field: the world's walls.
        poses: (robots, 3) x mm, y mm, heading degrees (origin at the field's lower-left corner,
            heading 0 along +x, counter-clockwise); every pose is a robot, so robots see each
            other.
        settings: ``sensor_mode``, ``sensor_rays``, ``sensor_formula``, ``body_radius`` and
            ``robot_sensing``; defaults if None.

    Returns:
        One tuple of seven readings 0..255 per robot.
    """
    settings = settings or _DEFAULTS
    array = np.ascontiguousarray(np.asarray(poses, dtype=np.float64).reshape(-1, 3))
    edges, rays = sensor_tables(settings)
    out = np.zeros((array.shape[0], SENSORS), dtype=np.int64)
    sense_all(
        array,
        np.ascontiguousarray(field.segments, dtype=np.float64),
        edges,
        rays,
        settings.sensor_mode == "rays",
        settings.sensor_formula == "printed",
        settings.body_radius,
        settings.robot_sensing == "centre",
        out,
    )
    return [tuple(int(v) for v in row) for row in out]
