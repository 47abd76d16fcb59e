import io

from mocap2anim.progress import Progress


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


def test_bar_on_a_terminal_shows_frames_rate_and_time_left(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    out = FakeTerminal()
    with Progress("track", total=200, stream=out) as bar:
        for _ in range(200):
            bar.update()
    text = out.getvalue()
    assert "200/200 frames" in text and "frames/s" in text and "left" in text and text.endswith("\n")


def test_quiet_when_not_a_terminal_or_in_ci(monkeypatch):
    out = io.StringIO()
    with Progress("track", total=10, stream=out) as bar:
        bar.update(10)
    assert out.getvalue() == "" and bar.done == 10
    monkeypatch.setenv("CI", "true")
    out = FakeTerminal()
    with Progress("track", total=10, stream=out) as bar:
        bar.update(10)
    assert out.getvalue() == ""
