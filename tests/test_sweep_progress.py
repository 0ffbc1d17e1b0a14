"""The progress of a batch: a bar on a terminal, plain lines otherwise (app/batch/progress.py)."""

from __future__ import annotations

import io

from app.batch.progress import Progress


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_terminal_gets_a_bar_with_done_rate_and_eta_redrawn_in_place() -> None:
    out = Terminal()
    p = Progress(200, stream=out)
    p.start -= 10.0  # as if the batch began 10 s ago
    p.update(50)
    text = out.getvalue()
    assert text.startswith("\r[") and "#" * 7 + "." in text
    assert "50/200 flights (25 %)" in text and "flights/s" in text and "ETA 0:3" in text
    assert "\n" not in text
    p.update(200)
    p.close()
    assert out.getvalue().endswith("\n") and "200/200 flights (100 %)" in out.getvalue()


def test_a_pipe_gets_plain_periodic_lines_and_the_last_one() -> None:
    out = io.StringIO()
    p = Progress(1000, stream=out)
    for done in range(100, 1001, 100):
        p.update(done)
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("100/1000 flights") and "ETA" in lines[0]
    assert lines[-1].startswith("1000/1000 flights (100 %)")
    assert len(lines) == 2  # the first line, then nothing for LINE_INTERVAL s, then the end
    assert "\r" not in out.getvalue() and "#" not in out.getvalue()


def test_an_interrupted_batch_ends_with_where_it_stopped() -> None:
    out = io.StringIO()
    p = Progress(1000, stream=out)
    p.update(100)
    p.update(300)
    p.close()
    assert out.getvalue().splitlines()[-1].startswith("300/1000 flights")
