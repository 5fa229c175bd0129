"""One overall progress figure per command: the model, the farm-log lines, the bar, warnings once.

:class:`prtusd.tools.display.OverallProgress` is checked against closed
forms on a hand-written sequence of phases; the bake's plan
(:func:`prtusd.bake.pipeline.progress_phases`) drives it on a real (tiny)
bake, whose plain progress lines must rise monotonically to 100 % across
uv, G-buffer, T0 and T1. Off a terminal a timer writes the line at the
interval through a long step that reports nothing.
"""

from __future__ import annotations

import io
import re
import time

import pytest
from click.testing import CliRunner

from prtusd.bake import pipeline
from prtusd.bake.settings import BakeSettings
from prtusd.cli import main
from prtusd.core.progress import RecordingReporter
from prtusd.testing import meshes
from prtusd.testing import stages as stagegen
from prtusd.tools import display
from prtusd.tools.display import OverallProgress, TerminalReporter

LINE = re.compile(r"prtusd: bake (\d+)%")


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_planned_phases_share_the_figure_by_weight():
    clock = Clock()
    p = OverallProgress(clock)
    p.plan([("a", 1.0), ("g", 1.0), ("g", 1.0), ("b", 5.0)])      # shares 1/8, 1/8, 1/8, 5/8
    p.begin("a", 4)
    p.advance(2)
    assert p.fraction() == pytest.approx(0.0625)
    p.begin("nested", 10)                  # detail only: moves nothing
    p.advance(10)
    assert p.fraction() == pytest.approx(0.0625)
    assert p.detail() == "a 2/4 · nested 10/10"
    p.end()
    p.end()
    assert p.fraction() == pytest.approx(0.125)
    p.begin("g", 3)
    p.advance(3)
    p.end()
    p.begin("b", 10)                       # the second "g" never ran: b completes it
    assert p.fraction() == pytest.approx(0.375)
    p.advance(4)
    assert p.fraction() == pytest.approx(0.375 + 0.625 * 0.4)
    clock.now = 10.0                       # 62.5 % in 10 s: 6 s to go
    assert p.eta() == pytest.approx(10.0 * 0.375 / 0.625)
    p.plan([("c", 1.0)])                   # a new plan shares what is left: never back
    assert p.fraction() == pytest.approx(0.625)
    p.end()
    p.begin("c", 2)
    p.advance(1)
    assert p.fraction() == pytest.approx(0.625 + 0.375 * 0.5)
    p.end()
    assert p.plan([]) is True and p.fraction() == 1.0


def test_without_a_plan_each_phase_is_its_own_display():
    p = OverallProgress(Clock())
    p.begin("render", 4)
    p.advance(1)
    assert p.fraction() == pytest.approx(0.25)
    assert p.end() is True                 # a top-level phase outside a plan ends its display
    p.begin("write", 2)
    assert p.fraction() == 0.0


def tiny_stage(folder, dome=True):
    b = stagegen.StageBuilder(folder / "scene.usda")
    b.mesh("Floor", meshes.plane(2.0))
    b.mesh("Ball", meshes.uv_sphere(0.5, segments=8, rings=4), translate=[0.0, 1.0, 0.0])
    if dome:
        b.dome()
    return b.save()


def test_farm_log_lines_rise_to_100_across_phases_and_warnings_appear_once(tmp_path):
    src = tiny_stage(tmp_path, dome=False)          # no DomeLight: one warning
    stream = io.StringIO()
    report = TerminalReporter(stream=stream, command="bake", interval=0.0)
    pipeline.bake_stage(str(src), str(tmp_path / "out" / "b.usda"),
                        BakeSettings(resolution=32, samples=4, bounces=1), report=report)
    report.warn(report.warnings[0])                 # the same message again: not repeated
    text = stream.getvalue()
    figures = [int(m.group(1)) for m in LINE.finditer(text)]
    assert len(figures) > 10 and figures == sorted(figures) and figures[-1] == 100
    assert len(set(figures)) > 5                    # it moves through the phases, not 0 then 100
    for phase in ("uv ", "gbuffer ", "bake ", "bounce "):
        assert f"({phase}" in text, phase
    warnings = [line for line in text.splitlines() if line.startswith("prtusd: warning:")]
    assert len(warnings) == 1 and "DomeLight" in warnings[0], warnings
    assert text.splitlines()[-1].startswith("prtusd: bake 100% (done in ")


def test_the_bake_announces_its_phases(tmp_path):
    src = tiny_stage(tmp_path)
    rec = RecordingReporter()
    pipeline.bake_stage(str(src), str(tmp_path / "out" / "b.usda"), BakeSettings(resolution=32, samples=4),
                        report=rec)
    before, after, done = rec.plans
    assert [t for t, _ in before] == ["uv", "bake"] and done == []
    assert [t for t, _ in after] == ["gbuffer", "gbuffer", "bake"]      # one G-buffer per mesh, then T0
    cost = pipeline.PHASE_COST
    assert dict(after[2:]) == {"bake": pytest.approx(cost["transfer"] * 2 * 32 ** 2 * 4)}
    assert [t for t, _ in rec.tasks if t in ("gbuffer", "bake")] == ["gbuffer", "gbuffer", "bake"]


def test_lines_come_at_the_interval_from_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv(display.INTERVAL_ENV, "0")
    assert display.progress_interval() == 0.0
    for bad in ("soon", "-1", "nan"):
        monkeypatch.setenv(display.INTERVAL_ENV, bad)
        assert display.progress_interval() == display.PROGRESS_INTERVAL
    src = tiny_stage(tmp_path)
    args = ["bake", str(src), "-o", str(tmp_path / "o" / "b.usda"), "--resolution", "32", "--samples", "4"]
    runner = CliRunner()
    ticking = runner.invoke(main, args + ["--force"], env={display.INTERVAL_ENV: "0"})
    assert ticking.exit_code == 0, ticking.stderr
    figures = [int(f) for f in LINE.findall(ticking.stderr)]
    assert figures and figures == sorted(figures) and figures[-1] == 100
    slow = runner.invoke(main, args + ["--force"], env={display.INTERVAL_ENV: "1000"})
    assert slow.exit_code == 0 and not LINE.search(slow.stderr)         # a short bake, no line
    quiet = runner.invoke(main, args + ["--force", "--quiet"], env={display.INTERVAL_ENV: "0"})
    assert quiet.exit_code == 0 and quiet.stderr == ""


class FakeTerminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_terminal_gets_one_bar_and_the_warning_above_it():
    stream = FakeTerminal()
    report = TerminalReporter(stream=stream, command="bake")
    report.plan([("uv", 1.0), ("bake", 3.0)])
    for task in ("uv", "bake"):
        report.begin(task, 4, "texels")
        for _ in range(4):
            report.advance(1, rays=100.0)
        if task == "bake":
            report.warn("something to know")
            report.warn("something to know")
        report.end()
    report.plan([])
    text = stream.getvalue()
    assert text.count("prtusd: warning: something to know\n") == 1
    assert text.endswith("\n") and text.count("\n") == 2              # the warning, then the closed bar
    draws = re.findall(r"bake +(\d+)%\|", text)
    assert draws[-1] == "100" and [int(d) for d in draws] == sorted(int(d) for d in draws)


def test_a_long_step_without_events_still_writes_lines_at_the_interval(monkeypatch):
    monkeypatch.setenv(display.INTERVAL_ENV, "0.05")
    stream = io.StringIO()
    report = TerminalReporter(stream=stream, command="bake")
    report.begin("uv", 2, "meshes")
    report.advance(1)
    time.sleep(0.3)                                 # one long step: no event at all
    report.end()                                    # the display's end stops the timer
    time.sleep(0.15)
    lines = stream.getvalue().splitlines()
    ticks = [line for line in lines if line.startswith("prtusd: bake 50% (uv 1/2 meshes, elapsed ")]
    assert 2 <= len(ticks) <= 7, lines              # 0.3 s / 0.05 s, give or take a busy scheduler
    assert all(re.fullmatch(r"prtusd: bake 50% \(uv 1/2 meshes, elapsed [\d.]+ s, ETA [\d.]+ s\)", t) for t in ticks)
    assert len(ticks) < 4 or len(set(ticks)) > 1    # 4 lines span ≥ 0.15 s: the elapsed time moves on
    assert lines[-1].startswith("prtusd: bake 100% (done in ") and len(lines) == len(ticks) + 1
    report.close()
    quiet = io.StringIO()
    silent = TerminalReporter(stream=quiet, command="bake", quiet=True, interval=0.05)
    silent.begin("uv", 2)
    time.sleep(0.15)
    silent.close()
    assert quiet.getvalue() == ""
