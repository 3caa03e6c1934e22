"""Progress of a command's stages (mecjax.cli.progress): a bar on a terminal, plain lines otherwise, nothing quiet."""

import io
import time

from mecjax.cli.progress import Stages


class Terminal(io.StringIO):
    def isatty(self):
        return True


def _run(stream, quiet=False):
    stages = Stages("identify", 2, quiet=quiet, stream=stream)
    with stages:
        with stages.stage("loading"):
            time.sleep(0.01)
        with stages.stage("fitting"):
            time.sleep(0.02)
        stages.note("a finding")
    return stages


def test_plain_lines_when_not_a_terminal():
    s = io.StringIO()
    stages = _run(s)
    assert s.getvalue().splitlines() == [
        "mecjax identify: [1/2] loading ...", "mecjax identify: [2/2] fitting ...", "a finding"]
    assert list(stages.times) == ["loading", "fitting"]
    assert stages.times["fitting"] >= 0.02 and stages.elapsed() >= sum(stages.times.values())


def test_a_bar_on_a_terminal():
    s = Terminal()
    _run(s)
    text = s.getvalue()
    assert "mecjax identify: fitting" in text and "2/2 stages" in text and "\r" in text  # redrawn in place
    assert "[1/2] loading ..." not in text
    assert "a finding" in text


def test_quiet_prints_only_notes():
    s = Terminal()
    stages = _run(s, quiet=True)
    assert s.getvalue() == "a finding\n" and len(stages.times) == 2


def test_a_repeated_stage_keeps_both_times():
    stages = Stages("demo", 2, stream=io.StringIO())
    for _ in range(2):
        with stages.stage("drawing figures"):
            pass
    assert list(stages.times) == ["drawing figures", "drawing figures (2)"]
