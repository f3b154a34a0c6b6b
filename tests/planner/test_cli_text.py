"""What a person reads: the progress line's phase, probabilities with their
95 % interval in words, change lines whose numbers differ, single-input
suggestions for an infeasible scenario."""

from __future__ import annotations

import io

from planner.cli import ProgressBar
from planner.search import Progress


def _line(**kw) -> str:
    base = dict(nodes=1234, elapsed_s=2.0, incumbent=200.0, lower_bound=100.0, open_nodes=5)
    return ProgressBar(io.StringIO()).line(Progress(**{**base, **kw}))


def test_the_progress_line_names_the_phase():
    search = _line()
    assert search.startswith("search [") and "gap 50.0%" in search
    assert search.count("#") == ProgressBar.WIDTH // 2
    resolves = _line(phase="sensitivity", tasks_done=3, tasks_total=8)
    assert resolves.startswith("sensitivity 3/8 [")
    assert resolves.count("#") == round(3 / 8 * ProgressBar.WIDTH)
    assert "nodes 1,234" in resolves and "2.0 s" in resolves
    assert _line(phase="explain").startswith("explain nodes 1,234")


def test_the_bar_draws_the_phase_of_a_review_in_progress():
    stream = io.StringIO()
    bar = ProgressBar(stream, delay_s=0.0, interval_s=0.0)
    bar.on_progress(Progress(10, 0.5, None, 0.0, 1, phase="skipped", tasks_done=7,
                             tasks_total=8))
    assert "skipped 7/8" in stream.getvalue()
