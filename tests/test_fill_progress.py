"""The table fill's progress bar: a total (the grid's states) and so an ETA from the start, never
full before the fill is done, full when it is."""

from __future__ import annotations

import io

import pytest

from armtwin.rl import Grid, build_table
from armtwin.rl.table import FillBar
from armtwin.urdf import load_robot


def test_the_bar_has_a_total_and_completes_only_when_told():
    bar = FillBar(10)
    bar.bar.fp = io.StringIO()
    assert bar.bar.total == 10
    bar.update(4)
    bar.update(25)                       # more checks than states never fills the bar early
    assert bar.bar.n == 9
    bar.finish()
    assert bar.bar.n == 10
    bar.close()


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_a_fill_shows_the_bar_over_its_states_and_completes_it(robot, make_twin, capsys, monkeypatch):
    seen = []
    original = FillBar.finish

    def finish(self):
        original(self)
        seen.append((self.bar.n, self.bar.total))

    monkeypatch.setattr(FillBar, "finish", finish)
    ps = load_robot(robot)
    grid = Grid.for_robot(ps, 6)
    build_table(make_twin(ps, None), grid, cache_dir=False, progress=True)
    assert seen == [(grid.n_states, grid.n_states)]
    assert f"filling the table ({grid.n_states} states)" in capsys.readouterr().err
