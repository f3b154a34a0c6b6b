"""Hand-made SVG pictures of the operator's review page.

Plain string building, every text escaped with ``markupsafe.escape``; each
function returns one ``<svg>`` element as ``markupsafe.Markup`` to be inlined
in a page.  No plotting library, no script, no stylesheet of its own.

* :func:`floor_map` -- the floor, obstacles, congestion zones, locations with
  their items, the robot's start and (given one task plan) the route with
  numbered stops;
* :func:`time_axis` and :func:`window_strip` -- a time axis and one strip per
  goal (its window, the plan's arrival spread) on a shared ``[t0, t1]``: same
  ``width``, ``t0`` and ``t1`` and a column of strips lines up under the axis;
* :func:`gantt` -- the task plan as a timeline (paper Fig. 7): one row per
  move / wait / pick / place step;
* :func:`mmss`, :func:`arrival_of`, :func:`axis_range` -- small helpers.

Every picture has ``role="img"``, a ``<title>`` and a ``<desc>`` (referenced
by ``aria-labelledby`` / ``aria-describedby``), a ``viewBox`` and
``width="100%"``.  Shapes carry ``fw-*`` classes and inline presentation
attributes as defaults, so a page stylesheet can restyle them (any CSS rule
beats a presentation attribute) and they look right without one.  Meaning
never rests on colour alone: kinds have text labels, shapes or dashes too.

Ids are ``fw-<id_prefix>-...``: give each picture of a page its own
``id_prefix``.  The strips and the axis, which take none by default, get a
serial number from this module.

The inputs are the app's stored JSON: the scenario document and the steps of
a task plan (``planner.plan.task_plan``: times in seconds since the plan's
start clock, coordinates in metres, y pointing north).
"""

from __future__ import annotations

import itertools
import math
import re
from typing import Any, Iterable, Optional, Sequence

from markupsafe import Markup, escape

__all__ = ["ID_PREFIX", "floor_map", "time_axis", "window_strip", "gantt", "mmss",
           "arrival_of", "axis_range", "zone_speed"]

ID_PREFIX = "fw"
SVG_NS = "http://www.w3.org/2000/svg"

# The palette of app/static/app.css (--ink, --muted, --line, --accent, ...).
INK = "#1b1f24"
MUTED = "#57606a"
LINE = "#d0d7de"
ACCENT = "#0b5cad"
OK = "#1a7f37"
WARN = "#9a6700"
BAD = "#b42318"
WINDOW = "#c8ddf5"
OBSTACLE = "#3d444d"
FLOOR_BG = "#ffffff"
MOVE = "#9cc0e6"
ZONE_LIGHT = (0xfd, 0xf1, 0xdc)  # a zone as fast as the free floor
ZONE_DARK = (0xc2, 0x7a, 0x2c)  # a zone at v_min in every world sample
FONT = "system-ui, 'DejaVu Sans', sans-serif"
HALO = f'stroke="{FLOOR_BG}" stroke-width="3" stroke-linejoin="round" paint-order="stroke"'

_serial = itertools.count(1)
_TICK_STEPS = (1, 2, 5, 10, 15, 30, 60, 120, 300, 600, 900, 1200, 1800, 3600, 7200, 10800,
               21600, 43200, 86400)
_GRID_MAX_LINES = 200  # grid lines each way; more and a coarser grid is drawn
_GRID_MIN_PX = 8.0  # nor lines closer than this (a grey wash, not a grid)
_NAME_MAX = 40  # characters of a label drawn in full (the <title> has all)


# ---------------------------------------------------------------------------
# small helpers


def _e(s: Any) -> str:
    return str(escape(s))


def _n(x: float) -> str:
    """A coordinate, two decimals at most."""
    s = f"{x:.2f}"
    if s.endswith("00"):
        s = s[:-3]
    elif s.endswith("0"):
        s = s[:-1]
    return "0" if s == "-0" else s


def _text_w(s: str, size: float) -> float:
    """A generous estimate of the width of a text in a sans-serif font."""
    return len(s) * size * 0.6


def _short(s: str, n: int = _NAME_MAX) -> str:
    return s if len(s) <= n else s[:n - 1] + "…"


def _base_id(id_prefix: Optional[str], kind: str) -> str:
    """``fw-<id_prefix>-<kind>``: a map and a gantt given the same prefix do
    not clash either; no prefix, a serial number."""
    if id_prefix is None:
        id_prefix = str(next(_serial))
    clean = re.sub(r"[^A-Za-z0-9_-]", "-", str(id_prefix)) or "x"
    return f"{ID_PREFIX}-{clean}-{kind}"


def _svg_open(kind: str, base: str, w: float, h: float, title: str, desc: str,
              attrs: str = "") -> list[str]:
    return [
        f'<svg xmlns="{SVG_NS}" class="fw-pic fw-{kind}" role="img" '
        f'aria-labelledby="{base}-title" aria-describedby="{base}-desc" '
        f'viewBox="0 0 {_n(w)} {_n(h)}" width="100%" preserveAspectRatio="xMidYMin meet" '
        f'font-family="{FONT}" font-size="12" fill="{INK}"{attrs}>',
        f'<title id="{base}-title">{_e(title)}</title>',
        f'<desc id="{base}-desc">{_e(desc)}</desc>',
    ]


def _f(x: Any, default: float = 0.0) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return default
    return v if math.isfinite(v) else default


def mmss(seconds: float) -> str:
    """Seconds as m:ss, rounded to the second: 644 -> "10:44", -5 -> "-0:05",
    3725 -> "62:05"."""
    try:
        x = float(seconds)
    except (TypeError, ValueError):
        return "–"
    if not math.isfinite(x):
        return "–"
    s = int(math.floor(abs(x) + 0.5))
    sign = "-" if x < 0 and s > 0 else ""
    return f"{sign}{s // 60}:{s % 60:02d}"


def _dur(seconds: float) -> str:
    """A duration in words-ish: "45 s", "2:05 min"."""
    s = abs(seconds)
    return f"{s:.0f} s" if s < 59.5 else f"{mmss(s)} min"


def arrival_of(steps: Optional[Sequence[dict]], goal: str) -> Optional[tuple[float, float, float]]:
    """(t_p10, t_p50, t_p90) of the place step of ``goal`` in a task plan, or
    None when the plan does not place it."""
    found = None
    for st in steps or ():
        if st.get("kind") == "place" and st.get("goal") == goal:
            found = (_f(st.get("t_p10")), _f(st.get("t_p50")), _f(st.get("t_p90")))
    return found


def axis_range(scenario: dict, steps_lists: Iterable[Sequence[dict]]) -> tuple[float, float]:
    """A shared time range [t0, t1] in seconds: from 0 (or anything earlier)
    to the latest goal deadline or step end (t_p90), rounded out to whole
    minutes; at least one minute long."""
    lo, hi = 0.0, 0.0
    for g in scenario.get("goals") or ():
        lo = min(lo, _f(g.get("t_min")))
        hi = max(hi, _f(g.get("t_max")), _f(g.get("t_min")))
    for steps in steps_lists or ():
        for st in steps or ():
            lo = min(lo, _f(st.get("s_p10")), _f(st.get("t_p10")))
            hi = max(hi, _f(st.get("t_p90")), _f(st.get("s_p90")))
    t0 = math.floor(lo / 60.0) * 60.0
    t1 = math.ceil(hi / 60.0) * 60.0
    if t1 <= t0:
        t1 = t0 + 60.0
    return float(t0), float(t1)


def _ticks(t0: float, t1: float, px: float,
           min_px: float = 56.0) -> tuple[float, list[float], list[float]]:
    """Tick spacing (s), major and minor tick times for [t0, t1] drawn over px."""
    span = t1 - t0
    step = _TICK_STEPS[-1]
    for st in _TICK_STEPS:
        if st / span * px >= min_px:
            step = st
            break
    else:
        step = 86400 * math.ceil(span / 86400 / max(px / min_px, 1))
    minor_step = step / 5 if step % 5 == 0 and step >= 300 else step / 2
    if minor_step / span * px < 6:
        minor_step = 0
    first = math.ceil(t0 / step - 1e-9) * step
    n = int(math.floor((t1 - first) / step + 1e-9)) + 1
    major = [first + k * step for k in range(max(n, 0))]
    minor: list[float] = []
    if minor_step:
        m0 = math.ceil(t0 / minor_step - 1e-9) * minor_step
        k = 0
        while m0 + k * minor_step <= t1 + 1e-9:
            t = m0 + k * minor_step
            if abs(t / step - round(t / step)) > 1e-6:
                minor.append(t)
            k += 1
    return step, major, minor


def _step_words(step: float) -> str:
    return f"{step:g} s" if step < 60 else f"{step / 60:g} min"


def _axis_parts(t0: float, t1: float, x0: float, x1: float, y: float, *,
                up: bool, labels: bool = True) -> list[str]:
    """An axis line at y from x0 to x1 with m:ss labels: ticks and labels
    above the line when ``up`` (an axis over the rows), below otherwise."""
    _, major, minor = _ticks(t0, t1, x1 - x0)
    k = (x1 - x0) / (t1 - t0)
    out = [f'<g class="fw-axis" stroke="{MUTED}" stroke-width="1">',
           f'<line class="fw-axis-line" x1="{_n(x0)}" y1="{_n(y)}" x2="{_n(x1)}" y2="{_n(y)}"/>']
    d = -1 if up else 1
    if minor:
        path = "".join(f"M{_n(x0 + (t - t0) * k)} {_n(y)}v{d * 3}" for t in minor)
        out.append(f'<path class="fw-tick fw-tick-minor" d="{path}"/>')
    path = "".join(f"M{_n(x0 + (t - t0) * k)} {_n(y)}v{d * 6}" for t in major)
    out.append(f'<path class="fw-tick" d="{path}"/></g>')
    if labels:
        out.append(f'<g class="fw-tick-labels" font-size="12" fill="{INK}" stroke="none">')
        ty = y - 9 if up else y + 17
        for t in major:
            x = x0 + (t - t0) * k
            anchor = "middle"
            if x - x0 < 14:
                anchor = "start"
            elif x1 - x < 14:
                anchor = "end"
            out.append(f'<text class="fw-tick-label" x="{_n(x)}" y="{_n(ty)}" '
                       f'text-anchor="{anchor}">{mmss(t)}</text>')
        out.append("</g>")
    return out


def _gridlines(t0: float, t1: float, x0: float, x1: float, y0: float, y1: float) -> str:
    _, major, _ = _ticks(t0, t1, x1 - x0)
    k = (x1 - x0) / (t1 - t0)
    path = "".join(f"M{_n(x0 + (t - t0) * k)} {_n(y0)}V{_n(y1)}" for t in major)
    return f'<path class="fw-gridline" d="{path}" stroke="{LINE}" stroke-width="1" fill="none"/>'


def _wrap_words(text: str, chars: int) -> list[str]:
    """Words of a text in lines of at most ``chars`` characters (a longer
    word gets a line of its own)."""
    lines: list[str] = []
    cur = ""
    for word in text.split(" "):
        if cur and len(cur) + 1 + len(word) > chars:
            lines.append(cur)
            cur = word
        else:
            cur = f"{cur} {word}" if cur else word
    lines.append(cur)
    return lines


def _flow_legend(entries: Sequence[tuple[float, Any, str]], x0: float, y0: float,
                 width: float, *, size: float = 12.0, gap: float = 22.0
                 ) -> tuple[list[str], float]:
    """Legend entries laid out left to right, wrapping at ``width``; an entry
    is (symbol width, symbol drawer f(x, y_mid) -> svg, text), its text in
    several lines when it is wider than a row.  Returns the elements and the
    height used."""
    out: list[str] = []
    line_h = size + 3
    row_h = size + 12
    x, y, h = x0, y0, row_h
    for sw, draw, text in entries:
        avail = width - sw - 6
        lines = [text]
        if _text_w(text, size) > avail:
            lines = _wrap_words(text, max(int(avail / (size * 0.6)), 8))
        w = sw + 6 + max(_text_w(ln, size) for ln in lines)
        eh = row_h + line_h * (len(lines) - 1)
        if x > x0 and x + w > x0 + width:
            x, y, h = x0, y + h, row_h
        h = max(h, eh)
        mid = y + row_h / 2
        tx = _n(x + sw + 6)
        tsp = "".join(f'<tspan x="{tx}" dy="{0 if i == 0 else _n(line_h)}">{_e(ln)}</tspan>'
                      for i, ln in enumerate(lines))
        out.append(f'<g class="fw-legend-item">{draw(x, mid)}'
                   f'<text x="{tx}" y="{_n(mid + size * 0.36)}">{tsp}</text></g>')
        x += w + gap
    return out, (y - y0) + h


# ---------------------------------------------------------------------------
# the congestion model (docs/model.md section 3)


def _phi(z: float) -> float:
    return math.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)


def _Phi(z: float) -> float:
    return 0.5 * (1.0 + math.erf(z / math.sqrt(2.0)))


def zone_speed(scenario: dict, zone: dict) -> tuple[float, float]:
    """(expected speed of a cell of the zone when congested, expected speed
    factor of the zone over all world samples as a share of v_max).

    When congested a cell's speed is clip(v_max - d, v_min, v_max) with
    d ~ Normal(v_max - v_avg, v_maxdelay / 2), that is the mean of a normal
    of mean v_avg clipped to [v_min, v_max]; the zone is congested with
    probability p_congested and at v_max otherwise."""
    robot = scenario.get("robot") or {}
    sim = scenario.get("simulation") or {}
    v_max = _f(robot.get("v_max"), 1.3) or 1.3
    v_min = min(_f(sim.get("v_min"), 0.1), v_max)
    mu = _f(zone.get("v_avg"), v_max)
    sd = max(_f(zone.get("v_maxdelay"), 0.0), 0.0) / 2.0
    p = min(max(_f(zone.get("p_congested"), 1.0), 0.0), 1.0)
    if sd <= 0:
        v = min(max(mu, v_min), v_max)
    else:
        a, b = (v_min - mu) / sd, (v_max - mu) / sd
        v = (v_min * _Phi(a) + v_max * (1.0 - _Phi(b)) + mu * (_Phi(b) - _Phi(a))
             + sd * (_phi(a) - _phi(b)))
        v = min(max(v, v_min), v_max)
    return v, (p * v + (1.0 - p) * v_max) / v_max


def _zone_fill(factor: float, v_min_factor: float) -> str:
    """White-ish for a zone as fast as the floor, darker the slower."""
    span = max(1.0 - v_min_factor, 1e-9)
    t = min(max((1.0 - factor) / span, 0.0), 1.0)
    r, g, b = (round(lo + (hi - lo) * t) for lo, hi in zip(ZONE_LIGHT, ZONE_DARK))
    return f"#{r:02x}{g:02x}{b:02x}"


def _pct(p: float) -> str:
    return f"{p * 100:.0f}\u00a0%"  # no line break before the sign


# ---------------------------------------------------------------------------
# floor map


class _Boxes:
    """What is already drawn on the map: hard boxes (labels, markers, stop
    badges), soft boxes (obstacles, which a label may cover) and the cells of
    a coarse raster the route passes through; the next label goes where it
    covers least of them."""

    CELL = 6.0

    def __init__(self, w: float, h: float):
        self.w, self.h = w, h
        self.boxes: list[tuple[float, float, float, float]] = []
        self.soft: list[tuple[float, float, float, float]] = []
        self.lines: set[tuple[int, int]] = set()
        self._segments: set[tuple[tuple[float, float], tuple[float, float]]] = set()

    def add(self, x0: float, y0: float, x1: float, y1: float) -> None:
        self.boxes.append((x0, y0, x1, y1))

    def add_line(self, pts: Sequence[tuple[float, float]]) -> None:
        c = self.CELL
        lines = self.lines
        seen = self._segments
        for a, b in zip(pts, pts[1:]):
            if (a, b) in seen or (b, a) in seen:
                continue
            seen.add((a, b))
            (ax, ay), (bx, by) = a, b
            n = max(int(math.hypot(bx - ax, by - ay) / c), 1)
            dx, dy = (bx - ax) / n, (by - ay) / n
            for i in range(n + 1):
                lines.add((int((ax + dx * i) // c), int((ay + dy * i) // c)))

    @staticmethod
    def _overlaps(box: tuple[float, float, float, float],
                  boxes: Sequence[tuple[float, float, float, float]]) -> float:
        x0, y0, x1, y1 = box
        area = 0.0
        for b0, c0, b1, c1 in boxes:
            if b0 >= x1 or b1 <= x0 or c0 >= y1 or c1 <= y0:
                continue
            area += (min(x1, b1) - max(x0, b0)) * (min(y1, c1) - max(y0, c0))
        return area

    def cost(self, box: tuple[float, float, float, float]) -> float:
        c = self._overlaps(box, self.boxes) * 10.0 + self._overlaps(box, self.soft) * 0.3
        if self.lines:
            k = self.CELL
            lines = self.lines
            c += 60.0 * sum(1 for i in range(int(box[0] // k), int(box[2] // k) + 1)
                            for j in range(int(box[1] // k), int(box[3] // k) + 1)
                            if (i, j) in lines)
        out_w = max(0.0, -box[0]) + max(0.0, box[2] - self.w)
        out_h = max(0.0, -box[1]) + max(0.0, box[3] - self.h)
        return c + (out_w + out_h) * 1000.0

    def place(self, candidates: Sequence[tuple[Any, tuple[float, float, float, float]]]) -> Any:
        """The candidate (value, box) of least cost, earlier ones preferred a little."""
        best, best_c = candidates[0], None
        for n, cand in enumerate(candidates):
            c = self.cost(cand[1]) + 40.0 * n
            if best_c is None or c < best_c:
                best, best_c = cand, c
        self.add(*best[1])
        return best[0]


def _rect_m(r: dict, w_m: float, h_m: float) -> Optional[tuple[float, float, float, float]]:
    """A rectangle in metres, normalised and clipped to the floor (None if empty)."""
    x0, x1 = sorted((_f(r.get("x0")), _f(r.get("x1"))))
    y0, y1 = sorted((_f(r.get("y0")), _f(r.get("y1"))))
    x0, x1 = max(x0, 0.0), min(x1, w_m)
    y0, y1 = max(y0, 0.0), min(y1, h_m)
    if x1 < x0 or y1 < y0:
        return None
    return x0, y0, x1, y1


def _wrap(words: Sequence[str], width: int) -> list[str]:
    lines: list[str] = []
    cur = ""
    for w in words:
        piece = w if not cur else f"{cur}, {w}"
        if cur and len(piece) > width:
            lines.append(cur + ",")
            cur = w
        else:
            cur = piece
    if cur:
        lines.append(cur)
    return lines


def _nice_length(target: float) -> float:
    if target <= 0:
        return 1.0
    e = 10 ** math.floor(math.log10(target))
    for m in (5, 2, 1):
        if m * e <= target:
            return m * e
    return e


def _arrow(x: float, y: float, angle: float, cls: str = "fw-route-arrow",
           fill: str = ACCENT) -> str:
    return (f'<path class="{cls}" d="M-5 -4.5L5 0L-5 4.5z" fill="{fill}" '
            f'stroke="{FLOOR_BG}" stroke-width="1" '
            f'transform="translate({_n(x)} {_n(y)}) rotate({angle:.1f})"/>')


def _polyline_mid(pts: Sequence[tuple[float, float]], frac: float) -> tuple[float, float, float]:
    """The point at ``frac`` of a polyline's length and the direction there (deg)."""
    segs = [(a, b, math.hypot(b[0] - a[0], b[1] - a[1])) for a, b in zip(pts, pts[1:])]
    total = sum(s[2] for s in segs)
    if total <= 0:
        return pts[0][0], pts[0][1], 0.0
    goal = total * frac
    for a, b, ln in segs:
        if ln > 0 and goal <= ln:
            t = goal / ln
            return (a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t,
                    math.degrees(math.atan2(b[1] - a[1], b[0] - a[0])))
        goal -= ln
    a, b, _ = segs[-1]
    return b[0], b[1], math.degrees(math.atan2(b[1] - a[1], b[0] - a[0]))


def _stop_words(k: int, st: dict) -> str:
    kind = st.get("kind", "")
    item = st.get("item_name") or st.get("item") or ""
    return f"{k} {kind} {item} ({st.get('goal', '')})"


def floor_map(scenario: dict, steps: Optional[list[dict]] = None, *, title: str = "Floor map",
              id_prefix: str = "map") -> Markup:
    """The floor seen from above, north up: grid, obstacles, congestion zones
    (the darker the slower on average, labelled with the speed when
    congested and the chance of congestion), every location with its items,
    the robot's start; with ``steps`` (one task plan) the route along each
    move's grid path and the pick/place stops numbered in order.

    Pixel coordinates: the floor rectangle (class ``fw-floor``) spans the
    floor; x grows east, y is flipped (north up)."""
    base = _base_id(id_prefix, "map")
    floor = scenario.get("floor") or {}
    w_m = _f(floor.get("width_m"), 100.0) or 100.0
    h_m = _f(floor.get("height_m"), 100.0) or 100.0
    cell = _f(floor.get("cell_m"), 0.0)
    inner = 640.0  # px of the floor's longer side: about 1:1 on a tablet
    s = inner / max(w_m, h_m)
    fw, fh = w_m * s, h_m * s
    margin = 28.0
    vw = max(fw + 2 * margin, 560.0)
    ox = (vw - fw) / 2.0
    top = margin
    oy = top + fh  # pixel y of the floor's y = 0

    def px(x: float) -> float:
        return ox + x * s

    def py(y: float) -> float:
        return oy - y * s

    locations = [l for l in scenario.get("locations") or () if isinstance(l, dict)]
    loc_xy = {str(l.get("id")): (px(_f(l.get("x"))), py(_f(l.get("y")))) for l in locations}
    loc_label = {str(l.get("id")): (str(l.get("name") or "").strip() or str(l.get("id")))
                 for l in locations}
    items_at: dict[str, list[str]] = {}
    for it in scenario.get("items") or ():
        items_at.setdefault(str(it.get("location")), []).append(
            str(it.get("name") or "").strip() or str(it.get("id")))
    robot = scenario.get("robot") or {}
    start = str(robot.get("start", ""))
    v_max = _f(robot.get("v_max"), 1.3) or 1.3
    v_min = min(_f((scenario.get("simulation") or {}).get("v_min"), 0.1), v_max)
    steps = list(steps or [])

    body: list[str] = []
    desc: list[str] = [f"{w_m:g} m by {h_m:g} m floor seen from above, north up."]

    # floor and grid
    body.append(f'<rect class="fw-floor" x="{_n(ox)}" y="{_n(top)}" width="{_n(fw)}" '
                f'height="{_n(fh)}" fill="{FLOOR_BG}" stroke="none"/>')

    # zones (under the grid, so the cells show through)
    zones = [z for z in scenario.get("zones") or () if isinstance(z, dict)]
    zone_labels: list[tuple[float, float, float, float, str, str]] = []
    if zones:
        body.append('<g class="fw-zones">')
        for z in zones:
            r = _rect_m(z, w_m, h_m)
            if r is None:
                continue
            v_c, factor = zone_speed(scenario, z)
            p = min(max(_f(z.get("p_congested"), 1.0), 0.0), 1.0)
            zid = str(z.get("id", ""))
            words = (f"zone {zid}: congested with a {_pct(p)} chance, then about "
                     f"{v_c:.2f} m/s; on average {v_c * p + v_max * (1 - p):.2f} m/s "
                     f"({_pct(factor)} of full speed {v_max:g} m/s)")
            desc.append(words[0].upper() + words[1:] + ".")
            x0, y0, x1, y1 = px(r[0]), py(r[3]), px(r[2]), py(r[1])
            body.append(f'<g class="fw-zone" data-zone="{_e(zid)}" '
                        f'data-speed-factor="{factor:.3f}"><title>{_e(words)}</title>'
                        f'<rect x="{_n(x0)}" y="{_n(y0)}" width="{_n(x1 - x0)}" '
                        f'height="{_n(y1 - y0)}" fill="{_zone_fill(factor, v_min / v_max)}" '
                        f'stroke="{WARN}" stroke-width="1.5" stroke-dasharray="6 3"/></g>')
            zone_labels.append((x0, y0, x1, y1, zid,
                                f"≈{v_c:.2f}\u00a0m/s when congested, {_pct(p)}"))
        body.append("</g>")

    grid_step = cell
    if cell > 0:
        factors = (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000)
        for fct in factors:
            grid_step = cell * fct
            if (max(w_m, h_m) / grid_step <= _GRID_MAX_LINES and grid_step * s >= _GRID_MIN_PX):
                break
        else:
            grid_step = 0.0
    if grid_step > 0:
        # inner lines only (the floor's edge is drawn on its own)
        nx = math.ceil(w_m / grid_step - 1e-9)
        ny = math.ceil(h_m / grid_step - 1e-9)
        d = "".join(f"M{_n(px(i * grid_step))} {_n(top)}V{_n(oy)}" for i in range(1, nx))
        d += "".join(f"M{_n(ox)} {_n(py(j * grid_step))}H{_n(ox + fw)}" for j in range(1, ny))
        if d:
            body.append(f'<path class="fw-grid" d="{d}" fill="none" stroke="{LINE}" '
                        f'stroke-width="0.75"/>')
        if grid_step == cell:
            grid_words = f"grid lines every {grid_step:g} m (the {cell:g} m cells)"
        else:
            grid_words = (f"grid lines every {grid_step:g} m ({grid_step / cell:g} cells of "
                          f"{cell:g} m)")
        desc.append(grid_words[0].upper() + grid_words[1:] + ".")
    else:
        grid_words = ""
    body.append(f'<rect class="fw-floor-edge" x="{_n(ox)}" y="{_n(top)}" width="{_n(fw)}" '
                f'height="{_n(fh)}" fill="none" stroke="{MUTED}" stroke-width="1.5"/>')

    boxes = _Boxes(vw, oy + margin)  # labels stay above the legend

    # obstacles
    obstacles = [o for o in (floor.get("obstacles") or ()) if isinstance(o, dict)]
    if obstacles:
        body.append(f'<g class="fw-obstacles" fill="{OBSTACLE}" stroke="{INK}" stroke-width="1">')
        for o in obstacles:
            r = _rect_m(o, w_m, h_m)
            if r is None:
                continue
            x0, y0, x1, y1 = px(r[0]), py(r[3]), px(r[2]), py(r[1])
            boxes.soft.append((x0, y0, x1, y1))
            body.append(f'<rect class="fw-obstacle" x="{_n(x0)}" y="{_n(y0)}" '
                        f'width="{_n(x1 - x0)}" height="{_n(y1 - y0)}">'
                        f'<title>obstacle {r[0]:g}–{r[2]:g} m east, {r[1]:g}–{r[3]:g} m north'
                        f'</title></rect>')
        body.append("</g>")
        desc.append(f"{len(obstacles)} obstacle{'s' if len(obstacles) != 1 else ''} (solid, "
                    f"blocked).")

    zone_label_at = len(body)  # zone labels go here, placed once the rest is known

    # the route
    stops: list[tuple[int, dict]] = []
    if steps:
        body.append(f'<g class="fw-route-legs" fill="none" stroke="{ACCENT}" stroke-width="3" '
                    f'stroke-linejoin="round" stroke-linecap="round">')
        arrows: list[str] = []
        arrow_at: list[tuple[float, float]] = []
        n_move = 0
        for i, st in enumerate(steps):
            if st.get("kind") != "move":
                continue
            n_move += 1
            pts = [(px(_f(p[0])), py(_f(p[1]))) for p in st.get("path") or ()
                   if isinstance(p, (list, tuple)) and len(p) >= 2]
            if len(pts) < 2:
                continue
            words = (f"move {n_move}: {st.get('from_name') or st.get('from', '')} → "
                     f"{st.get('to_name') or st.get('to', '')}, {_f(st.get('distance_m')):.0f} m, "
                     f"arrives {mmss(_f(st.get('t_p50')))} (10 %: {mmss(_f(st.get('t_p10')))}, "
                     f"90 %: {mmss(_f(st.get('t_p90')))})")
            points = " ".join(f"{_n(x)},{_n(y)}" for x, y in pts)
            body.append(f'<polyline class="fw-route" data-step="{i}" points="{points}">'
                        f'<title>{_e(words)}</title></polyline>')
            for frac in (0.5, 0.35, 0.65, 0.25, 0.75):
                ax, ay, ang = _polyline_mid(pts, frac)
                if all(math.hypot(ax - bx, ay - by) > 14 for bx, by in arrow_at):
                    break
            arrow_at.append((ax, ay))
            boxes.add_line(pts)
            arrows.append(_arrow(ax, ay, ang))
        body.append("</g>")
        body.extend(arrows)
        stops = [(k, st) for k, st in enumerate(
            (st for st in steps if st.get("kind") in ("pick", "place")), 1)]

    # location markers (before the labels are placed: labels avoid them)
    body.append('<g class="fw-locations">')
    for l in locations:
        lid = str(l.get("id"))
        x, y = loc_xy[lid]
        items = items_at.get(lid, [])
        words = loc_label[lid] + (f" ({lid})" if loc_label[lid] != lid else "")
        if items:
            words += ": items " + ", ".join(items)
        if lid == start:
            words += "; the robot's start"
        ring = ""
        if lid == start:
            ring = (f'<circle class="fw-start-ring" cx="{_n(x)}" cy="{_n(y)}" r="11" fill="none" '
                    f'stroke="{INK}" stroke-width="2" stroke-dasharray="4 2"/>')
        body.append(f'<g class="fw-loc" data-loc="{_e(lid)}"><title>{_e(words)}</title>{ring}'
                    f'<rect x="{_n(x - 5)}" y="{_n(y - 5)}" width="10" height="10" '
                    f'fill="{FLOOR_BG}" stroke="{INK}" stroke-width="2"/></g>')
        boxes.add(x - 7, y - 7, x + 7, y + 7)
    body.append("</g>")

    # numbered stops, in a row above (or below) their location
    if stops:
        at: dict[str, list[tuple[int, dict]]] = {}
        for k, st in stops:
            at.setdefault(str(st.get("location")), []).append((k, st))
        body.append(f'<g class="fw-stops" font-size="11" font-weight="700" text-anchor="middle">')
        per_row = 6
        badges: dict[int, str] = {}
        for lid, group in at.items():
            if lid not in loc_xy:
                continue
            x, y = loc_xy[lid]
            rows = math.ceil(len(group) / per_row)
            above = y - 20 - 19 * (rows - 1) > 10
            for idx, (k, st) in enumerate(group):
                row, col = divmod(idx, per_row)
                in_row = min(per_row, len(group) - row * per_row)
                bx = x + (col - (in_row - 1) / 2) * 19
                by = (y - 20 - 19 * row) if above else (y + 20 + 19 * row)
                kind = st.get("kind")
                tip = (_stop_words(k, st) + f" at {st.get('location_name') or lid}, done "
                       f"{mmss(_f(st.get('t_p50')))} (10 %: {mmss(_f(st.get('t_p10')))}, "
                       f"90 %: {mmss(_f(st.get('t_p90')))})")
                if kind == "pick":
                    shape = (f'<circle cx="{_n(bx)}" cy="{_n(by)}" r="8.5" fill="{ACCENT}" '
                             f'stroke="{FLOOR_BG}" stroke-width="1"/>')
                else:
                    shape = (f'<rect x="{_n(bx - 8)}" y="{_n(by - 8)}" width="16" height="16" '
                             f'rx="2" fill="{OK}" stroke="{FLOOR_BG}" stroke-width="1"/>')
                badges[k] = (f'<g class="fw-stop fw-stop-{kind}" data-stop="{k}" '
                             f'data-goal="{_e(st.get("goal", ""))}"><title>{_e(tip)}</title>'
                             f'{shape}<text class="fw-stop-num" x="{_n(bx)}" y="{_n(by + 4)}" '
                             f'fill="#fff">{k}</text></g>')
                boxes.add(bx - 9, by - 9, bx + 9, by + 9)
        body.extend(badges[k] for k in sorted(badges))  # in the order of the stops
        body.append("</g>")
        desc.append(f"Route with {len(stops)} stop{'s' if len(stops) != 1 else ''}: "
                    + "; ".join(f"{_stop_words(k, st)} at "
                                f"{st.get('location_name') or st.get('location')}"
                                for k, st in stops) + ".")

    # zone labels: drawn over the obstacles and under the route, in the
    # corner of the zone where they cover least of the route, markers and badges
    zl: list[str] = []
    for x0, y0, x1, y1, zid, words in zone_labels:
        # wrapped to the zone's width (a narrow zone gets more lines)
        chars = max(int((x1 - x0 - 8) / (11 * 0.58)), 18)
        lines = [_short(zid, max(chars, 20))] + _wrap_words(words, chars)
        w = max(_text_w(ln, 11) for ln in lines) * 0.92
        h = 13.0 * len(lines) + 3
        cands = [(("start", x0 + 4, y0 + 13), (x0 + 2, y0 + 2, x0 + 6 + w, y0 + 2 + h)),
                 (("end", x1 - 4, y0 + 13), (x1 - 6 - w, y0 + 2, x1 - 2, y0 + 2 + h)),
                 (("start", x0 + 4, y1 - h + 10), (x0 + 2, y1 - 2 - h, x0 + 6 + w, y1 - 2)),
                 (("end", x1 - 4, y1 - h + 10), (x1 - 6 - w, y1 - 2 - h, x1 - 2, y1 - 2))]
        anchor, tx, ty = boxes.place(cands)
        tsp = "".join(f'<tspan x="{_n(tx)}" dy="{0 if i == 0 else 13}"'
                      + (' font-weight="700"' if i == 0 else "") + f">{_e(ln)}</tspan>"
                      for i, ln in enumerate(lines))
        zl.append(f'<text class="fw-zone-label" data-zone="{_e(zid)}" x="{_n(tx)}" y="{_n(ty)}" '
                  f'text-anchor="{anchor}" font-size="11" {HALO}>{tsp}</text>')
    body.insert(zone_label_at, "".join(zl))

    # labels: name (bold) and the items below it, placed where they overlap least
    body.append(f'<g class="fw-loc-labels" {HALO}>')
    if start in loc_xy:
        x, y = loc_xy[start]
        w = _text_w("start", 11) * 0.9
        anchor, tx, ty = boxes.place([
            (("end", x - 14, y + 4), (x - 14 - w, y - 7, x - 14, y + 6)),
            (("start", x + 14, y + 4), (x + 14, y - 7, x + 14 + w, y + 6)),
            (("middle", x, y + 26), (x - w / 2, y + 15, x + w / 2, y + 28)),
            (("middle", x, y - 16), (x - w / 2, y - 27, x + w / 2, y - 14)),
        ])
        body.append(f'<text class="fw-start" x="{_n(tx)}" y="{_n(ty)}" text-anchor="{anchor}" '
                    f'font-size="11" font-weight="700" font-style="italic">start</text>')
        desc.append(f"The robot starts at {loc_label[start]}.")
    for l in locations:
        lid = str(l.get("id"))
        x, y = loc_xy[lid]
        name = _short(loc_label[lid])
        lines = _wrap(items_at.get(lid, []), 26)
        if len(lines) > 3:
            rest = sum(1 for ln in lines[2:] for _ in ln.split(", "))
            lines = lines[:2] + [f"and {rest} more"]
        w = max([_text_w(name, 12.5)] + [_text_w(ln, 10.5) for ln in lines])
        h = 15 + 13 * len(lines)
        g = 14.0 if lid == start else 9.0  # clear of the start ring
        cands = [
            (("start", x + g + 1, y + 4), (x + g, y - 9, x + g + w, y - 9 + h)),
            (("end", x - g - 1, y + 4), (x - g - w, y - 9, x - g, y - 9 + h)),
            (("middle", x, y + g + 15), (x - w / 2, y + g + 1, x + w / 2, y + g + 1 + h)),
            (("middle", x, y - g - 5 - 13 * len(lines)),
             (x - w / 2, y - g - 1 - h, x + w / 2, y - g - 1)),
        ]
        anchor, tx, ty = boxes.place(cands)
        body.append(f'<text class="fw-loc-label" data-loc="{_e(lid)}" x="{_n(tx)}" y="{_n(ty)}" '
                    f'text-anchor="{anchor}" font-size="12.5" font-weight="700">{_e(name)}</text>')
        if lines:
            tsp = "".join(f'<tspan x="{_n(tx)}" dy="{0 if i == 0 else 13}">{_e(ln)}</tspan>'
                          for i, ln in enumerate(lines))
            body.append(f'<text class="fw-items" data-loc="{_e(lid)}" x="{_n(tx)}" '
                        f'y="{_n(ty + 14)}" text-anchor="{anchor}" font-size="10.5" '
                        f'fill="{MUTED}">{tsp}</text>')
    body.append("</g>")
    desc.insert(1, f"{len(locations)} location{'s' if len(locations) != 1 else ''}: "
                + "; ".join(f"{loc_label[str(l.get('id'))]}"
                            + (f" (items {', '.join(items_at[str(l.get('id'))])})"
                               if items_at.get(str(l.get("id"))) else "")
                            for l in locations) + ".")
    if steps and not stops:
        desc.append("The plan has no stops.")

    # legend, below the floor
    lx = margin / 2
    ly = oy + 14

    def sw_obstacle(x: float, y: float) -> str:
        return f'<rect x="{_n(x)}" y="{_n(y - 7)}" width="18" height="14" fill="{OBSTACLE}"/>'

    def sw_zone(x: float, y: float) -> str:
        out = []
        for i, f in enumerate((0.9, 0.65, 0.4)):
            out.append(f'<rect x="{_n(x + i * 15)}" y="{_n(y - 7)}" width="15" height="14" '
                       f'fill="{_zone_fill(f, v_min / v_max)}" stroke="{WARN}" '
                       f'stroke-width="1" stroke-dasharray="3 2"/>')
        return "".join(out)

    def sw_loc(x: float, y: float) -> str:
        return (f'<rect x="{_n(x + 4)}" y="{_n(y - 5)}" width="10" height="10" fill="{FLOOR_BG}" '
                f'stroke="{INK}" stroke-width="2"/>')

    def sw_start(x: float, y: float) -> str:
        return (f'<circle cx="{_n(x + 11)}" cy="{_n(y)}" r="9" fill="none" stroke="{INK}" '
                f'stroke-width="2" stroke-dasharray="4 2"/>' + sw_loc(x + 2, y))

    def sw_route(x: float, y: float) -> str:
        return (f'<line x1="{_n(x)}" y1="{_n(y)}" x2="{_n(x + 34)}" y2="{_n(y)}" stroke="{ACCENT}" '
                f'stroke-width="3" stroke-linecap="round"/>'
                + _arrow(x + 17, y, 0.0, "fw-legend-arrow"))

    def sw_pick(x: float, y: float) -> str:
        return (f'<circle cx="{_n(x + 9)}" cy="{_n(y)}" r="8.5" fill="{ACCENT}"/>'
                f'<text x="{_n(x + 9)}" y="{_n(y + 4)}" fill="#fff" font-size="11" '
                f'font-weight="700" text-anchor="middle">1</text>')

    def sw_place(x: float, y: float) -> str:
        return (f'<rect x="{_n(x + 1)}" y="{_n(y - 8)}" width="16" height="16" rx="2" fill="{OK}"/>'
                f'<text x="{_n(x + 9)}" y="{_n(y + 4)}" fill="#fff" font-size="11" '
                f'font-weight="700" text-anchor="middle">2</text>')

    bar_m = _nice_length(max(w_m, h_m) / 5)
    bar_px = bar_m * s

    def sw_scale(x: float, y: float) -> str:
        return (f'<path class="fw-scale" d="M{_n(x)} {_n(y - 4)}v6H{_n(x + bar_px)}v-6" '
                f'fill="none" stroke="{INK}" stroke-width="1.5"/>')

    def sw_north(x: float, y: float) -> str:
        return (f'<path d="M{_n(x + 6)} {_n(y - 8)}l5 12h-10z" fill="{INK}"/>'
                f'<text x="{_n(x + 15)}" y="{_n(y + 4)}" font-weight="700">N</text>')

    entries: list[tuple[float, Any, str]] = [
        (36, sw_north, "north is up"),
        (bar_px, sw_scale, f"{bar_m:g} m" + (f"; {grid_words}" if grid_words else "")),
        (18, sw_obstacle, "obstacle (blocked)"),
        (45, sw_zone, "congestion zone: the darker, the slower on average; label: "
                      "mean speed when congested, chance of congestion"),
        (18, sw_loc, "location, its items below the name"),
        (22, sw_start, "the robot's start"),
    ]
    if steps:
        entries += [(34, sw_route, "route, arrow: direction of travel"),
                    (18, sw_pick, "pick stop, numbered in order"),
                    (18, sw_place, "place stop")]
    legend, lh = _flow_legend(entries, lx, ly, vw - margin)
    vh = ly + lh + 8

    out = _svg_open("floor-map", base, vw, vh, title, " ".join(desc),
                    ' data-testid="floor-map"')
    out.extend(body)
    out.append('<g class="fw-legend">')
    out.extend(legend)
    out.append("</g></svg>")
    return Markup("".join(out))


# ---------------------------------------------------------------------------
# time axis and window strips


def _norm_range(t0: float, t1: float) -> tuple[float, float]:
    t0, t1 = _f(t0), _f(t1)
    if t1 <= t0:
        t1 = t0 + 60.0
    return t0, t1


def time_axis(t0: float, t1: float, *, width: int = 600, height: int = 28,
              id_prefix: Optional[str] = None) -> Markup:
    """An axis strip for [t0, t1] (seconds) with m:ss labels, ticks every
    1, 2, 5, 10 ... min (or seconds on a short range); the x of time t is
    (t - t0) / (t1 - t0) * width, as in :func:`window_strip`."""
    t0, t1 = _norm_range(t0, t1)
    width = max(int(width), 10)
    height = max(int(height), 20)
    base = _base_id(id_prefix, "axis")
    step, _, _ = _ticks(t0, t1, width)
    out = _svg_open("time-axis", base, width, height, f"Time axis {mmss(t0)} to {mmss(t1)}",
                    f"Time in minutes and seconds from {mmss(t0)} to {mmss(t1)}, labelled every "
                    f"{_step_words(step)}.", ' data-testid="time-axis"'
                    f' data-t0="{_n(t0)}" data-t1="{_n(t1)}"')
    out.extend(_axis_parts(t0, t1, 0.0, float(width), height - 1.0, up=True))
    out.append("</svg>")
    return Markup("".join(out))


def window_strip(t_min: float, t_max: float, arrival: Optional[tuple[float, float, float]], *,
                 t0: float, t1: float, width: int = 600, height: int = 28, label: str = "",
                 id_prefix: Optional[str] = None) -> Markup:
    """One goal on the shared axis [t0, t1]: its time window as a bar (with
    edge lines, visible even when the window has no width), and when
    ``arrival`` (t_p10, t_p50, t_p90 of the place step) is given, a whisker
    from the 10th to the 90th percentile and a dot at the median; a median
    after t_max is drawn hollow with a "late" label."""
    t0, t1 = _norm_range(t0, t1)
    width = max(int(width), 10)
    height = max(int(height), 12)
    base = _base_id(id_prefix, "strip")
    a, b = sorted((_f(t_min), _f(t_max)))
    k = width / (t1 - t0)

    def X(t: float) -> float:
        return (min(max(t, t0), t1) - t0) * k

    words = f"window {mmss(a)}–{mmss(b)}"
    late = skipped = False
    if arrival is not None:
        p10, p50, p90 = (_f(v) for v in arrival)
        late = p50 > b + 1e-6
        words += (f"; arrives {mmss(p50)} (10 %: {mmss(p10)}, 90 %: {mmss(p90)})")
        if late:
            words += f"; late: the median arrival is {_dur(p50 - b)} after the window closes"
        elif p90 > b + 1e-6:
            words += "; the 90 % arrival is after the window closes"
    else:
        words += "; not delivered in this plan"
        skipped = True
    if label:
        words = f"{label}: {words}"
    mid = height / 2.0
    top, bot = 4.0, height - 4.0
    out = _svg_open("window-strip", base, width, height, words, words,
                    ' data-testid="window-strip"' + (' data-late="true"' if late else ""))
    out.append(_gridlines(t0, t1, 0.0, float(width), 0.0, float(height)))
    xa, xb = X(a), X(b)
    out.append(f'<rect class="fw-window" x="{_n(xa)}" y="{_n(top)}" width="{_n(xb - xa)}" '
               f'height="{_n(bot - top)}" fill="{WINDOW}"/>')
    out.append(f'<path class="fw-window-edge" d="M{_n(xa)} {_n(top)}V{_n(bot)}M{_n(xb)} {_n(top)}'
               f'V{_n(bot)}" stroke="{ACCENT}" stroke-width="2" fill="none"/>')
    if arrival is not None:
        x10, x50, x90 = X(p10), X(p50), X(p90)
        cap = 5.0
        out.append(f'<path class="fw-arrival-spread" d="M{_n(x10)} {_n(mid)}H{_n(x90)}'
                   f'M{_n(x10)} {_n(mid - cap)}V{_n(mid + cap)}M{_n(x90)} {_n(mid - cap)}'
                   f'V{_n(mid + cap)}" stroke="{INK}" stroke-width="1.5" fill="none"/>')
        if late:
            out.append(f'<path class="fw-late-span" d="M{_n(xb)} {_n(mid)}H{_n(x50)}" '
                       f'stroke="{BAD}" stroke-width="3" stroke-dasharray="3 2" fill="none"/>')
            out.append(f'<rect class="fw-arrival fw-late" x="{_n(x50 - 4.5)}" y="{_n(mid - 4.5)}" '
                       f'width="9" height="9" fill="{FLOOR_BG}" stroke="{BAD}" stroke-width="2.5" '
                       f'transform="rotate(45 {_n(x50)} {_n(mid)})"/>')
            lw = _text_w("late", 11)
            if x50 + 9 + lw <= width:
                lx, anchor = x50 + 9, "start"
            else:
                lx, anchor = x50 - 9, "end"
            out.append(f'<text class="fw-late-label" x="{_n(lx)}" y="{_n(mid + 4)}" '
                       f'text-anchor="{anchor}" font-size="11" font-weight="700" fill="{BAD}" '
                       f'{HALO}>late</text>')
        else:
            out.append(f'<circle class="fw-arrival" cx="{_n(x50)}" cy="{_n(mid)}" r="4.5" '
                       f'fill="{INK}" stroke="{FLOOR_BG}" stroke-width="1"/>')
    if skipped:
        tw = _text_w("not delivered", 11) * 0.9
        if xb + 6 + tw <= width:
            tx, anchor = xb + 6, "start"
        elif xa - 6 - tw >= 0:
            tx, anchor = xa - 6, "end"
        else:
            tx, anchor = (xa + xb) / 2, "middle"
        out.append(f'<text class="fw-not-delivered" x="{_n(tx)}" y="{_n(mid + 4)}" '
                   f'text-anchor="{anchor}" font-size="11" font-style="italic" fill="{MUTED}" '
                   f'{HALO}>not delivered</text>')
    out.append("</svg>")
    return Markup("".join(out))


# ---------------------------------------------------------------------------
# gantt


_KIND_CODE = {"move": "m", "wait": "w", "pick": "p", "place": "pl"}


def _step_label(st: dict) -> str:
    kind = str(st.get("kind", ""))
    item = st.get("item_name") or st.get("item") or ""
    goal = st.get("goal", "")
    if kind == "move":
        to = (st.get("to_name") or st.get("to") or st.get("location_name")
              or st.get("location", ""))
        return f"move → {to}"
    if kind == "wait":
        return f"wait at {st.get('location_name') or st.get('location', '')} ({goal})"
    if kind in ("pick", "place"):
        return f"{kind} {item} ({goal})"
    return f"{kind} ({goal})"


def gantt(steps: list[dict], *, t0: Optional[float] = None, t1: Optional[float] = None,
          title: str = "Task timeline", id_prefix: str = "gantt") -> Markup:
    """The task plan as a timeline (paper Fig. 7): one row per step, a bar
    from its median start to its median end, a line above the bar for the
    10-90 % spread of the start and one below for the end; place rows show
    the goal's window behind the bar.  Kinds differ by colour, by the row's
    text ("move → Machine 2", "pick shaft (g3)") and by a code in the bar
    (m, w, p, pl); waits are hatched."""
    base = _base_id(id_prefix, "gantt")
    steps = list(steps or [])
    W = 720.0
    if not steps:
        out = _svg_open("gantt", base, W, 44, title, "The plan has no steps: it attempts no goal.",
                        ' data-testid="gantt"')
        out.append(f'<text x="12" y="27" font-size="14" fill="{MUTED}">No steps: this plan '
                   f'attempts no goal.</text></svg>')
        return Markup("".join(out))
    if t0 is None or t1 is None:
        a0, a1 = axis_range({}, [steps])
        t0 = a0 if t0 is None else t0
        t1 = a1 if t1 is None else t1
    t0, t1 = _norm_range(t0, t1)
    labels = [_short(_step_label(st), 34) for st in steps]
    lw = min(max(max(_text_w(l, 12) for l in labels) + 18, 130.0), 290.0)
    x0, x1 = lw, W - 18.0
    k = (x1 - x0) / (t1 - t0)

    def X(t: float) -> float:
        return x0 + (min(max(t, t0), t1) - t0) * k

    row_h = 30.0
    axis_top = 30.0
    y_rows = axis_top + 6
    y_end = y_rows + row_h * len(steps)
    hatch = f"{base}-hatch"
    n_kinds = {}
    for st in steps:
        n_kinds[st.get("kind")] = n_kinds.get(st.get("kind"), 0) + 1
    desc = (f"{len(steps)} steps from {mmss(min(_f(s.get('s_p50')) for s in steps))} to "
            f"{mmss(max(_f(s.get('t_p50')) for s in steps))} (medians): "
            + ", ".join(f"{n} {kind}" for kind, n in n_kinds.items()) + ". "
            + "; ".join(f"{i + 1}. {_step_label(st)} {mmss(_f(st.get('s_p50')))}–"
                        f"{mmss(_f(st.get('t_p50')))}" for i, st in enumerate(steps)) + ".")
    body: list[str] = [
        f'<defs><pattern id="{hatch}" width="6" height="6" patternUnits="userSpaceOnUse" '
        f'patternTransform="rotate(45)"><rect width="6" height="6" fill="#eef1f4"/>'
        f'<line x1="0" y1="0" x2="0" y2="6" stroke="{MUTED}" stroke-width="2.5"/></pattern></defs>'
    ]
    for i in range(len(steps)):
        if i % 2 == 1:
            body.append(f'<rect class="fw-row-band" x="0" y="{_n(y_rows + i * row_h)}" '
                        f'width="{_n(W)}" height="{_n(row_h)}" fill="#f6f8fa"/>')
    body.append(_gridlines(t0, t1, x0, x1, axis_top, y_end))
    body.extend(_axis_parts(t0, t1, x0, x1, axis_top, up=True))
    fills = {"move": (MOVE, ACCENT), "wait": (f"url(#{hatch})", MUTED), "pick": (ACCENT, ACCENT),
             "place": (OK, OK)}
    code_ink = {"move": INK, "wait": INK, "pick": "#fff", "place": "#fff"}
    for i, st in enumerate(steps):
        kind = str(st.get("kind", ""))
        y = y_rows + i * row_h
        ym = y + row_h / 2
        s10, s50, s90 = (_f(st.get(f"s_p{p}")) for p in (10, 50, 90))
        e10, e50, e90 = (_f(st.get(f"t_p{p}")) for p in (10, 50, 90))
        label = labels[i]
        where = st.get("location_name") or st.get("location") or ""
        tip = (f"{i + 1}. {_step_label(st)}" + (f" at {where}" if kind in ("pick", "place") else "")
               + f": {mmss(s50)}–{mmss(e50)} (medians); start 10–90 %: {mmss(s10)}–{mmss(s90)}; "
               f"end 10–90 %: {mmss(e10)}–{mmss(e90)}")
        if kind == "move" and st.get("distance_m") is not None:
            tip += f"; {_f(st.get('distance_m')):.0f} m"
        if kind == "wait" and st.get("share_waiting") is not None:
            tip += f"; waits in {_pct(_f(st.get('share_waiting')))} of the samples"
        if kind == "place" and st.get("success") is not None:
            tip += (f"; window {mmss(_f(st.get('t_min')))}–{mmss(_f(st.get('t_max')))}, "
                    f"on time in {_pct(_f(st.get('success')))}")
        fill, stroke = fills.get(kind, ("#8c959f", INK))
        body.append(f'<g class="fw-row fw-step-{_e(kind)}" data-step="{i}" data-kind="{_e(kind)}">'
                    f'<title>{_e(tip)}</title>')
        body.append(f'<text class="fw-row-label" x="{_n(x0 - 8)}" y="{_n(ym + 4)}" '
                    f'text-anchor="end">{_e(label)}</text>')
        if kind == "place" and st.get("t_max") is not None:
            wa, wb = sorted((_f(st.get("t_min")), _f(st.get("t_max"))))
            xa, xb = X(wa), X(wb)
            body.append(f'<rect class="fw-window" x="{_n(xa)}" y="{_n(y + 2)}" '
                        f'width="{_n(xb - xa)}" height="{_n(row_h - 4)}" fill="{WINDOW}"/>'
                        f'<path class="fw-window-edge" d="M{_n(xa)} {_n(y + 2)}v{_n(row_h - 4)}'
                        f'M{_n(xb)} {_n(y + 2)}v{_n(row_h - 4)}" stroke="{ACCENT}" '
                        f'stroke-width="1.5" stroke-dasharray="3 2" fill="none"/>')
        bx = X(s50)
        bw = max(X(e50) - bx, 2.0)
        body.append(f'<rect class="fw-bar fw-bar-{_e(kind)}" x="{_n(bx)}" y="{_n(ym - 5)}" '
                    f'width="{_n(bw)}" height="10" fill="{fill}" stroke="{stroke}" '
                    f'stroke-width="1" data-s="{_n(s50)}" data-t="{_n(e50)}"/>')
        code = _KIND_CODE.get(kind, "")
        if code and bw >= _text_w(code, 9) + 4:
            body.append(f'<text class="fw-bar-code" x="{_n(bx + bw / 2)}" y="{_n(ym + 3.2)}" '
                        f'text-anchor="middle" font-size="9" font-weight="700" '
                        f'fill="{code_ink.get(kind, INK)}">{code}</text>')
        ya, yb = ym - 8, ym + 8
        body.append(f'<path class="fw-whisker-start" d="M{_n(X(s10))} {_n(ya)}H{_n(X(s90))}'
                    f'M{_n(X(s10))} {_n(ya - 2.5)}v5M{_n(X(s90))} {_n(ya - 2.5)}v5" '
                    f'stroke="{MUTED}" stroke-width="1.25" fill="none"/>')
        body.append(f'<path class="fw-whisker-end" d="M{_n(X(e10))} {_n(yb)}H{_n(X(e90))}'
                    f'M{_n(X(e10))} {_n(yb - 2.5)}v5M{_n(X(e90))} {_n(yb - 2.5)}v5" stroke="{INK}" '
                    f'stroke-width="1.25" fill="none"/>')
        body.append("</g>")
    body.extend(_axis_parts(t0, t1, x0, x1, y_end + 2, up=False))
    body.append(f'<text class="fw-axis-title" x="{_n(x1)}" y="{_n(y_end + 34)}" text-anchor="end" '
                f'font-size="11" fill="{MUTED}">time (m:ss)</text>')

    def sw_bar(kind: str) -> Any:
        fill, stroke = fills[kind]

        def draw(x: float, y: float) -> str:
            return (f'<rect x="{_n(x)}" y="{_n(y - 5.5)}" width="26" height="11" fill="{fill}" '
                    f'stroke="{stroke}"/><text x="{_n(x + 13)}" y="{_n(y + 3.2)}" font-size="9" '
                    f'font-weight="700" text-anchor="middle" fill="{code_ink[kind]}">'
                    f'{_KIND_CODE[kind]}</text>')
        return draw

    def sw_window(x: float, y: float) -> str:
        return (f'<rect x="{_n(x)}" y="{_n(y - 8)}" width="26" height="16" fill="{WINDOW}"/>'
                f'<path d="M{_n(x)} {_n(y - 8)}v16M{_n(x + 26)} {_n(y - 8)}v16" stroke="{ACCENT}" '
                f'stroke-width="1.5" stroke-dasharray="3 2"/>')

    def sw_whisker(dy: float) -> Any:
        def draw(x: float, y: float) -> str:
            yy = y + dy
            return (f'<rect x="{_n(x + 8)}" y="{_n(y - 4)}" width="14" height="8" fill="{MOVE}" '
                    f'stroke="{ACCENT}"/><path d="M{_n(x)} {_n(yy)}H{_n(x + 30)}M{_n(x)} '
                    f'{_n(yy - 2.5)}v5M{_n(x + 30)} {_n(yy - 2.5)}v5" '
                    f'stroke="{MUTED if dy < 0 else INK}" stroke-width="1.25" fill="none"/>')
        return draw

    entries = [(26, sw_bar("move"), "move"), (26, sw_bar("wait"), "wait (hatched)"),
               (26, sw_bar("pick"), "pick"), (26, sw_bar("place"), "place"),
               (26, sw_window, "goal's window (place rows)"),
               (30, sw_whisker(-7), "line above: start, 10–90 %"),
               (30, sw_whisker(7), "line below: end, 10–90 %"),
               (0, lambda x, y: "", "bar: median start to median end")]
    legend, lh = _flow_legend(entries, 12.0, y_end + 42, W - 24)
    vh = y_end + 42 + lh + 6
    out = _svg_open("gantt", base, W, vh, title, desc,
                    f' data-testid="gantt" data-t0="{_n(t0)}" data-t1="{_n(t1)}" '
                    f'data-plot-x0="{_n(x0)}" data-plot-x1="{_n(x1)}"')
    out.extend(body)
    out.append('<g class="fw-legend" font-size="12">')
    out.extend(legend)
    out.append("</g></svg>")
    return Markup("".join(out))
