"""app/pictures.py: the SVG pictures of the review page, checked by parsing
them (xml.etree) and comparing positions and texts with the scenario and the
real review of the case-mixed preset."""

from __future__ import annotations

import copy
import math
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from markupsafe import Markup

from app import pictures as P
from planner import presets
from planner.cli import json_safe
from planner.plan import Instance
from planner.review import review

NS = "{http://www.w3.org/2000/svg}"


def svg(m: Markup) -> ET.Element:
    assert isinstance(m, Markup)
    root = ET.fromstring(str(m))
    assert root.tag == f"{NS}svg"
    return root


def texts(root: ET.Element, cls: str) -> list[ET.Element]:
    return [t for t in root.iter() if cls in (t.get("class") or "").split()]


def text_of(el: ET.Element) -> str:
    """The words of an element, its tspans (lines) joined by spaces (and
    no-break spaces as plain ones)."""
    return " ".join(t.strip() for t in el.itertext() if t.strip()).replace("\xa0", " ")


def nums(s: str) -> list[float]:
    return [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?", s)]


@pytest.fixture(scope="module")
def mixed() -> tuple[dict, dict]:
    """The case-mixed document and its review as the app stores it (the
    keys of ``fetchwise review --json``; the task plans do not depend on the
    sensitivity table, so it is left out to stay fast)."""
    doc = presets.preset_document("case-mixed")
    rv = review(Instance.build(presets.load_preset("case-mixed")), workers=1,
                with_sensitivity=False, with_skipped=False)
    return doc, json_safe(rv.to_dict())


@pytest.fixture(scope="module")
def plan1(mixed) -> list[dict]:
    return mixed[1]["task_plans"][0]


def check_accessible(root: ET.Element) -> None:
    assert root.get("role") == "img"
    assert root.get("width") == "100%"
    vb = nums(root.get("viewBox"))
    assert len(vb) == 4 and vb[2] > 0 and vb[3] > 0
    ids = {el.get("id"): el for el in root.iter() if el.get("id")}
    title = ids[root.get("aria-labelledby")]
    assert title.tag == f"{NS}title" and title.text.strip()
    assert ids[root.get("aria-describedby")].tag == f"{NS}desc"
    assert root[0].tag == f"{NS}title"
    all_ids = [el.get("id") for el in root.iter() if el.get("id")]
    assert len(all_ids) == len(set(all_ids))
    assert all(i.startswith(P.ID_PREFIX + "-") for i in all_ids)
    for el in root.iter():
        for v in el.attrib.values():
            for ref in re.findall(r"url\(#([^)]+)\)", v):
                assert ref in ids


def floor_transform(root: ET.Element, doc: dict):
    floor = next(r for r in root.iter(f"{NS}rect") if r.get("class") == "fw-floor")
    x, y, w, h = (float(floor.get(k)) for k in ("x", "y", "width", "height"))
    wm, hm = doc["floor"]["width_m"], doc["floor"]["height_m"]
    assert w / wm == pytest.approx(h / hm)  # one scale both ways

    def t(px: float, py: float) -> tuple[float, float]:
        return x + px / wm * w, y + h - py / hm * h
    return t


# ---------------------------------------------------------------------------
# helpers


def test_mmss():
    assert P.mmss(644) == "10:44"
    assert P.mmss(0) == "0:00"
    assert P.mmss(59.6) == "1:00"
    assert P.mmss(-5) == "-0:05"
    assert P.mmss(-0.2) == "0:00"
    assert P.mmss(3725) == "62:05"
    assert P.mmss(float("nan")) == "–"


def test_arrival_of_is_the_place_steps_end_percentiles(plan1):
    place = next(s for s in plan1 if s["kind"] == "place" and s["goal"] == "g3")
    assert P.arrival_of(plan1, "g3") == (place["t_p10"], place["t_p50"], place["t_p90"])
    assert P.arrival_of(plan1, "g1") is None  # case-mixed's best plan skips g1
    assert P.arrival_of([], "g3") is None


def test_axis_range_covers_every_window_and_step_in_whole_minutes(mixed):
    doc, rv = mixed
    t0, t1 = P.axis_range(doc, rv["task_plans"])
    assert t0 == 0 and t0 % 60 == 0 and t1 % 60 == 0
    assert t1 >= max(g["t_max"] for g in doc["goals"])
    assert t1 >= max(s["t_p90"] for steps in rv["task_plans"] for s in steps)
    assert t1 - 60 < max([g["t_max"] for g in doc["goals"]]
                         + [s["t_p90"] for steps in rv["task_plans"] for s in steps])
    assert P.axis_range({"goals": []}, []) == (0.0, 60.0)


def test_zone_speed_is_the_mean_of_the_clipped_normal():
    doc = presets.preset_document("case-mixed")
    rng = np.random.default_rng(0)
    v_max, v_min = doc["robot"]["v_max"], 0.1
    for z in doc["zones"]:
        d = rng.normal(v_max - z["v_avg"], z["v_maxdelay"] / 2, 400_000)
        mc = np.clip(v_max - d, v_min, v_max).mean()
        v, factor = P.zone_speed(doc, z)
        assert v == pytest.approx(mc, abs=0.003)
        p = z["p_congested"]
        assert factor == pytest.approx((p * mc + (1 - p) * v_max) / v_max, abs=0.003)


# ---------------------------------------------------------------------------
# floor map


def test_floor_map_draws_every_location_obstacle_and_zone(mixed):
    doc, _ = mixed
    root = svg(P.floor_map(doc))
    check_accessible(root)
    assert root.get("data-testid") == "floor-map"
    labels = {t.get("data-loc"): t.text for t in texts(root, "fw-loc-label")}
    assert labels == {l["id"]: l["name"] for l in doc["locations"]}
    tr = floor_transform(root, doc)
    rects = [r for r in texts(root, "fw-obstacle") if r.tag == f"{NS}rect"]
    assert len(rects) == len(doc["floor"]["obstacles"])
    for r, o in zip(rects, doc["floor"]["obstacles"]):
        x0, y1 = tr(o["x0"], o["y0"])
        x1, y0 = tr(o["x1"], o["y1"])
        got = [float(r.get(k)) for k in ("x", "y", "width", "height")]
        assert got == pytest.approx([x0, y0, x1 - x0, y1 - y0], abs=0.01)
    zone_labels = {t.get("data-zone"): text_of(t) for t in texts(root, "fw-zone-label")}
    for z in doc["zones"]:
        assert z["id"] in zone_labels[z["id"]]
        assert "m/s when congested" in zone_labels[z["id"]]
        assert f"{z['p_congested'] * 100:.0f} %" in zone_labels[z["id"]]
    items = {t.get("data-loc"): text_of(t) for t in texts(root, "fw-items")}
    assert "gear" in items["L8"] and "shaft" in items["L8"]
    assert [t.text for t in texts(root, "fw-start")] == ["start"]
    assert not texts(root, "fw-route") and not texts(root, "fw-stop")


def test_zone_shading_is_darker_the_slower(mixed):
    doc, _ = mixed
    root = svg(P.floor_map(doc))

    def lum(hexcol: str) -> float:
        r, g, b = (int(hexcol[i:i + 2], 16) for i in (1, 3, 5))
        return 0.2126 * r + 0.7152 * g + 0.0722 * b
    zones = [(float(g.get("data-speed-factor")), lum(g.find(f"{NS}rect").get("fill")))
             for g in texts(root, "fw-zone")]
    assert len(zones) == len(doc["zones"])
    zones.sort()
    lums = [l for _, l in zones]
    assert lums == sorted(lums)  # slowest first, darkest first
    assert "darker, the slower" in text_of(next(iter(texts(root, "fw-legend"))))


def test_the_route_follows_the_move_paths_and_stops_are_numbered_in_order(mixed, plan1):
    doc, _ = mixed
    root = svg(P.floor_map(doc, plan1, id_prefix="plan1-map"))
    check_accessible(root)
    tr = floor_transform(root, doc)
    lines = texts(root, "fw-route")
    moves = [(i, s) for i, s in enumerate(plan1) if s["kind"] == "move"]
    assert len(lines) == len(moves)
    for line, (i, st) in zip(lines, moves):
        assert line.get("data-step") == str(i)
        pts = nums(line.get("points"))
        want = [c for x, y in st["path"] for c in tr(x, y)]
        assert pts == pytest.approx(want, abs=0.01)
    assert len(texts(root, "fw-route-arrow")) == len(moves)
    stops = [s for s in plan1 if s["kind"] in ("pick", "place")]
    marks = texts(root, "fw-stop")
    assert [m.get("data-stop") for m in marks] == [str(k) for k in range(1, len(stops) + 1)]
    for m, st in zip(marks, stops):
        assert m.get("data-goal") == st["goal"]
        assert f"fw-stop-{st['kind']}" in m.get("class")
        assert text_of(next(iter(texts(m, "fw-stop-num")))) == m.get("data-stop")
        assert m.find(f"{NS}title").text.startswith(
            f"{m.get('data-stop')} {st['kind']} {st['item_name']} ({st['goal']})")
    first = marks[0].find(f"{NS}title").text
    assert first.startswith("1 pick shaft (g3)")
    # a stop's badge is near its location's marker
    loc = {l["id"]: tr(l["x"], l["y"]) for l in doc["locations"]}
    for m, st in zip(marks, stops):
        shape = m[1]
        cx = float(shape.get("cx") or float(shape.get("x")) + 8)
        cy = float(shape.get("cy") or float(shape.get("y")) + 8)
        lx, ly = loc[st["location"]]
        assert math.hypot(cx - lx, cy - ly) < 80


def test_names_are_escaped_and_round_trip():
    doc = presets.preset_document("case-mixed")
    doc["locations"][0]["name"] = '<b>&"x"'
    doc["locations"][1]["name"] = ""  # shown by its id
    doc["items"][3]["name"] = "a<i>&'c'"  # at L1
    doc["zones"][0]["id"] = "z<&>"
    m = P.floor_map(doc, [], title='Plan "1" <&>', id_prefix='x"<y')
    assert "<b>" not in str(m) and "<i>" not in str(m)
    root = svg(m)
    check_accessible(root)
    labels = {t.get("data-loc"): t.text for t in texts(root, "fw-loc-label")}
    assert labels["L1"] == '<b>&"x"' and labels["L2"] == "L2"
    l1_items = next(t for t in texts(root, "fw-items") if t.get("data-loc") == "L1")
    assert "a<i>&'c'" in text_of(l1_items)
    assert root.find(f"{NS}title").text == 'Plan "1" <&>'
    assert 'z<&>' in [g.get("data-zone") for g in texts(root, "fw-zone")]
    steps = [{"kind": "pick", "goal": 'g"<1>', "item_name": "a&b", "location": "L1",
              "location_name": '<b>&"x"', "s_p10": 1, "s_p50": 2, "s_p90": 3, "t_p10": 4,
              "t_p50": 5, "t_p90": 6}]
    g = svg(P.gantt(steps, title="T <&>"))
    assert [t.text for t in texts(g, "fw-row-label")] == ['pick a&b (g"<1>)']
    s = svg(P.window_strip(10, 20, None, t0=0, t1=60, label='<g1> & "x"'))
    assert s.find(f"{NS}title").text.startswith('<g1> & "x": window 0:10–0:20')


def test_two_pictures_on_one_page_share_no_ids(mixed, plan1):
    doc, _ = mixed
    page = (Markup("<div>")
            + P.floor_map(doc, plan1, id_prefix="a") + P.floor_map(doc, plan1, id_prefix="b")
            + P.gantt(plan1, id_prefix="a") + P.gantt(plan1, id_prefix="b")
            + P.time_axis(0, 600) + P.time_axis(0, 600)
            + P.window_strip(1, 2, None, t0=0, t1=60) + P.window_strip(1, 2, None, t0=0, t1=60)
            + Markup("</div>"))
    ids = [el.get("id") for el in ET.fromstring(page).iter() if el.get("id")]
    assert len(ids) == len(set(ids)) and len(ids) >= 16


def test_floor_map_handles_empty_and_extreme_floors(mixed):
    doc = copy.deepcopy(mixed[0])
    doc["zones"] = []
    doc["floor"]["obstacles"] = []
    root = svg(P.floor_map(doc, []))
    assert not texts(root, "fw-obstacle") and not texts(root, "fw-zone")
    # a 1000 m floor of 5 m cells: a coarser grid, never more than 200 lines each way
    big = copy.deepcopy(doc)
    big["floor"].update(width_m=1000, height_m=1000, cell_m=5)
    for l in big["locations"]:
        l["x"] *= 10
        l["y"] *= 10
    root = svg(P.floor_map(big))
    grid = next(iter(texts(root, "fw-grid")))
    assert 2 * 9 <= grid.get("d").count("M") <= 2 * 200
    step = float(re.search(r"Grid lines every (\d+) m \((\d+) cells of 5 m\)",
                           root.find(f"{NS}desc").text).group(1))
    assert step % 5 == 0 and step > 5
    xs = sorted({float(x) for x in re.findall(r"M([\d.]+) [\d.]+V", grid.get("d"))})
    floor = next(r for r in root.iter(f"{NS}rect") if r.get("class") == "fw-floor")
    assert xs[1] - xs[0] == pytest.approx(step / 1000 * float(floor.get("width")), abs=0.02)
    # a 10 m floor of 1 m cells: every cell line
    small = copy.deepcopy(doc)
    small["floor"].update(width_m=10, height_m=10, cell_m=1)
    for l in small["locations"]:
        l["x"] /= 10
        l["y"] /= 10
    root = svg(P.floor_map(small))
    assert next(iter(texts(root, "fw-grid"))).get("d").count("M") == 2 * 9
    check_accessible(root)


def test_floor_map_of_25_goals():
    doc = presets.random_document(25, 1)
    root = svg(P.floor_map(doc))
    check_accessible(root)
    items = " ".join(text_of(t) for t in texts(root, "fw-items"))
    shown = [f"item {k}" for k in range(1, 26) if re.search(rf"item {k}\b", items)]
    more = sum(int(n) for n in re.findall(r"and (\d+) more", items))
    assert len(shown) + more == 25


# ---------------------------------------------------------------------------
# time axis and window strips


def test_time_axis_ticks_are_mmss_at_sensible_steps():
    for t0, t1 in ((0, 1800), (0, 600), (120, 3720), (0, 45), (0, 20000)):
        root = svg(P.time_axis(t0, t1, width=600))
        check_accessible(root)
        labels = texts(root, "fw-tick-label")
        assert 2 <= len(labels) <= 12
        times = []
        for t in labels:
            m, s = t.text.split(":")
            times.append(int(m) * 60 + int(s))
            assert float(t.get("x")) == pytest.approx((times[-1] - t0) / (t1 - t0) * 600, abs=0.01)
        steps = {b - a for a, b in zip(times, times[1:])}
        assert len(steps) == 1
        assert steps.pop() in (1, 2, 5, 10, 15, 30, 60, 120, 300, 600, 900, 1200, 1800, 3600, 7200)


def test_window_strip_positions_are_proportional(mixed, plan1):
    doc, rv = mixed
    t0, t1 = P.axis_range(doc, rv["task_plans"])
    width = 600
    for g in doc["goals"]:
        arr = P.arrival_of(plan1, g["id"])
        root = svg(P.window_strip(g["t_min"], g["t_max"], arr, t0=t0, t1=t1, width=width,
                                  label=g["id"]))
        check_accessible(root)
        assert nums(root.get("viewBox")) == [0, 0, width, 28]
        bar = next(iter(texts(root, "fw-window")))
        x = (g["t_min"] - t0) / (t1 - t0) * width
        w = (g["t_max"] - g["t_min"]) / (t1 - t0) * width
        assert abs(float(bar.get("x")) - x) <= 0.5
        assert abs(float(bar.get("width")) - w) <= 0.5
        title = root.find(f"{NS}title").text
        assert title.startswith(f"{g['id']}: window {P.mmss(g['t_min'])}–{P.mmss(g['t_max'])}")
        if arr is None:
            assert "not delivered" in title
            assert not texts(root, "fw-arrival")
            continue
        assert f"arrives {P.mmss(arr[1])} (10 %: {P.mmss(arr[0])}, 90 %: {P.mmss(arr[2])})" in title
        dot = next(iter(texts(root, "fw-arrival")))
        assert abs(float(dot.get("cx")) - (arr[1] - t0) / (t1 - t0) * width) <= 0.5
        spread = nums(next(iter(texts(root, "fw-arrival-spread"))).get("d"))
        assert abs(spread[0] - (arr[0] - t0) / (t1 - t0) * width) <= 0.5
        assert abs(spread[2] - (arr[2] - t0) / (t1 - t0) * width) <= 0.5
        assert not texts(root, "fw-late-label")


def test_a_late_median_is_marked_in_words():
    root = svg(P.window_strip(100, 200, (150, 260, 400), t0=0, t1=600, label="g9"))
    assert [t.text for t in texts(root, "fw-late-label")] == ["late"]
    assert root.get("data-late") == "true"
    assert "late" in root.find(f"{NS}title").text
    assert texts(root, "fw-late-span")
    on_time = svg(P.window_strip(100, 200, (150, 190, 400), t0=0, t1=600))
    assert not texts(on_time, "fw-late-label") and on_time.get("data-late") is None
    # near the right end the word goes left of the mark, still inside
    edge = svg(P.window_strip(100, 200, (150, 598, 600), t0=0, t1=600))
    late = next(iter(texts(edge, "fw-late-label")))
    assert late.get("text-anchor") == "end" and float(late.get("x")) < 600


def test_a_zero_width_window_is_still_drawn():
    root = svg(P.window_strip(300, 300, (300, 300, 300), t0=0, t1=600))
    check_accessible(root)
    edges = nums(next(iter(texts(root, "fw-window-edge"))).get("d"))
    assert edges[0] == pytest.approx(300) and edges[3] == pytest.approx(300)
    assert "window 5:00–5:00" in root.find(f"{NS}title").text


# ---------------------------------------------------------------------------
# gantt


def test_gantt_has_one_row_per_step_and_bars_at_the_median_start(mixed, plan1):
    doc, rv = mixed
    t0, t1 = P.axis_range(doc, rv["task_plans"])
    root = svg(P.gantt(plan1, t0=t0, t1=t1, id_prefix="plan1"))
    check_accessible(root)
    rows = texts(root, "fw-row")
    assert len(rows) == len(plan1)
    x0, x1 = float(root.get("data-plot-x0")), float(root.get("data-plot-x1"))
    assert (float(root.get("data-t0")), float(root.get("data-t1"))) == (t0, t1)
    last_y = -1.0
    for row, st in zip(rows, plan1):
        assert row.get("data-kind") == st["kind"]
        bar = next(iter(texts(row, "fw-bar")))
        assert f"fw-bar-{st['kind']}" in bar.get("class")
        assert float(bar.get("x")) == pytest.approx(x0 + (st["s_p50"] - t0) / (t1 - t0) * (x1 - x0),
                                                      abs=0.01)
        end = x0 + (st["t_p50"] - t0) / (t1 - t0) * (x1 - x0)
        assert float(bar.get("x")) + float(bar.get("width")) == pytest.approx(
            max(end, float(bar.get("x")) + 2), abs=0.02)
        y = float(bar.get("y"))
        assert y > last_y  # rows top to bottom in step order
        last_y = y
        whisk = nums(next(iter(texts(row, "fw-whisker-end"))).get("d"))
        assert whisk[0] == pytest.approx(x0 + (st["t_p10"] - t0) / (t1 - t0) * (x1 - x0), abs=0.01)
        assert whisk[2] == pytest.approx(x0 + (st["t_p90"] - t0) / (t1 - t0) * (x1 - x0), abs=0.01)
        assert texts(row, "fw-whisker-start")
    labels = [t.text for t in texts(root, "fw-row-label")]
    assert labels[0] == "move → Machine 2" and labels[1] == "pick shaft (g3)"
    assert {l.split()[0] for l in labels} == {s["kind"] for s in plan1}
    legend = text_of(next(iter(texts(root, "fw-legend"))))
    for word in ("move", "wait", "pick", "place", "start, 10–90 %", "end, 10–90 %"):
        assert word in legend
    assert all(":" in t.text for t in texts(root, "fw-tick-label"))


def test_gantt_of_no_steps_and_of_an_instant_step():
    root = svg(P.gantt([]))
    check_accessible(root)
    assert not texts(root, "fw-row") and "no goal" in text_of(root)
    st = {"kind": "place", "goal": "g1", "item_name": "gear", "s_p10": 60, "s_p50": 60,
          "s_p90": 60, "t_p10": 60, "t_p50": 60, "t_p90": 60, "t_min": 0, "t_max": 60}
    root = svg(P.gantt([st]))
    bar = next(iter(texts(root, "fw-bar")))
    assert float(bar.get("width")) > 0
    assert (float(root.get("data-t0")), float(root.get("data-t1"))) == (0.0, 60.0)


def test_every_picture_of_the_review_parses(mixed):
    doc, rv = mixed
    t0, t1 = P.axis_range(doc, rv["task_plans"])
    for k, steps in enumerate(rv["task_plans"], 1):
        check_accessible(svg(P.floor_map(doc, steps, id_prefix=f"map{k}")))
        check_accessible(svg(P.gantt(steps, t0=t0, t1=t1, id_prefix=f"gantt{k}")))
        check_accessible(svg(P.time_axis(t0, t1)))
        for g in doc["goals"]:
            check_accessible(svg(P.window_strip(g["t_min"], g["t_max"],
                                                P.arrival_of(steps, g["id"]), t0=t0, t1=t1)))
