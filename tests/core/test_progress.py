"""Tests of edgeparts.progress: the default factory, use_progress's scope, bars as contexts."""

from __future__ import annotations

import contextvars
import io
import sys
import threading

import pytest
import tqdm

from edgeparts.errors import InputError
from edgeparts.progress import SilentProgress, progress_bar, tqdm_progress, use_progress


class Terminal(io.StringIO):
    def isatty(self):
        return True


class Recorded:
    """A bar that records how it was made and used."""

    def __init__(self, *, total, desc, unit, initial, tag="recorded"):
        self.made = {"total": total, "desc": desc, "unit": unit, "initial": initial}
        self.tag = tag
        self.updates: list[int] = []
        self.closed = 0

    def update(self, n=1):
        self.updates.append(n)

    def close(self):
        self.closed += 1

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()


def tagged(tag):
    """A factory of Recorded bars carrying ``tag``."""
    return lambda **kwargs: Recorded(**kwargs, tag=tag)


# --- the default factory ----------------------------------------------------------------


def test_the_default_is_a_tqdm_bar_on_stderr_shown_on_a_terminal(monkeypatch):
    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)  # the stream of the moment the bar is made
    with progress_bar(4, "views", "view", initial=1) as bar:
        assert isinstance(bar, tqdm.tqdm)
        bar.update(3)
    text = terminal.getvalue()
    assert "views" in text
    assert "1/4" in text
    assert "4/4" in text
    assert "view/s" in text or "s/view" in text
    assert text.endswith("\n")  # closed: the last redraw is left on its own line


def test_the_default_shows_nothing_where_stderr_is_not_a_terminal(monkeypatch):
    log = io.StringIO()
    monkeypatch.setattr(sys, "stderr", log)
    with progress_bar(3, "views", "view") as bar:
        bar.update(3)
    assert log.getvalue() == ""


def test_tqdm_progress_is_the_default_factory():
    with use_progress(tagged("outer")):
        with use_progress(tqdm_progress), progress_bar(1, "x") as bar:
            assert isinstance(bar, tqdm.tqdm)
        with progress_bar(1, "x") as bar:
            assert bar.tag == "outer"


def test_no_description_is_no_bar_and_asks_no_factory():
    def refuse(**kwargs):
        raise AssertionError("the factory was called")

    with use_progress(refuse):
        bar = progress_bar(5, None, "task", initial=2)
    assert isinstance(bar, SilentProgress)
    bar.update(3)
    assert bar.n == 5
    assert not bar.closed
    bar.close()
    assert bar.closed


# --- use_progress -----------------------------------------------------------------------


def test_use_progress_passes_the_arguments_and_restores_the_default():
    with use_progress(Recorded):
        bar = progress_bar(8, "parts", "task", initial=3)
    assert isinstance(bar, Recorded)
    assert bar.made == {"total": 8, "desc": "parts", "unit": "task", "initial": 3}
    with progress_bar(1, "after") as after:
        assert isinstance(after, tqdm.tqdm)


def test_use_progress_restores_the_factory_after_an_exception():
    def fail_inside():
        with use_progress(SilentProgress):
            assert isinstance(progress_bar(1, "inside"), SilentProgress)
            raise KeyError("boom")

    with pytest.raises(KeyError, match="boom"):
        fail_inside()
    with progress_bar(1, "after") as after:
        assert isinstance(after, tqdm.tqdm)


def test_use_progress_nests():
    with use_progress(tagged("outer")):
        assert progress_bar(1, "a").tag == "outer"
        with use_progress(tagged("inner")):
            assert progress_bar(1, "b").tag == "inner"
            with use_progress(SilentProgress):
                assert isinstance(progress_bar(1, "c"), SilentProgress)
            assert progress_bar(1, "d").tag == "inner"
        assert progress_bar(1, "e").tag == "outer"


def test_use_progress_refuses_what_is_not_callable():
    with (
        pytest.raises(InputError, match=r"Expected a progress factory.*got str"),
        use_progress("tqdm"),  # type: ignore[arg-type]
    ):
        pass


# --- threads ----------------------------------------------------------------------------


def test_each_thread_has_its_own_factory():
    # Both threads set their factory, then both make a bar while the other's is set.
    both_set = threading.Barrier(2, timeout=10)
    tags: dict[str, str] = {}
    errors: list[BaseException] = []

    def work(name):
        try:
            with use_progress(tagged(name)):
                both_set.wait()
                tags[name] = progress_bar(1, name).tag
                both_set.wait()
        except BaseException as err:  # reported below, not lost in the thread
            errors.append(err)

    threads = [threading.Thread(target=work, args=(name,)) for name in ("one", "two")]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=20)
    assert errors == []
    assert tags == {"one": "one", "two": "two"}
    with progress_bar(1, "main") as bar:  # the main thread's is untouched
        assert isinstance(bar, tqdm.tqdm)


def test_a_new_thread_starts_with_the_default_unless_given_the_context():
    made: dict[str, object] = {}

    def make(name):
        made[name] = progress_bar(1, name)

    with use_progress(tagged("main")):
        plain = threading.Thread(target=make, args=("plain",))
        context = contextvars.copy_context()
        handed = threading.Thread(target=context.run, args=(make, "handed"))
        for thread in (plain, handed):
            thread.start()
            thread.join(timeout=20)
    assert isinstance(made["plain"], tqdm.tqdm)
    made["plain"].close()  # type: ignore[attr-defined]
    assert made["handed"].tag == "main"  # type: ignore[attr-defined]


# --- bars as context managers -----------------------------------------------------------


def test_a_bar_used_as_a_context_manager_closes_also_on_an_exception():
    with use_progress(Recorded):
        with progress_bar(3, "ok") as bar:
            bar.update(1)
            bar.update(2)
        assert (bar.updates, bar.closed) == ([1, 2], 1)
        made = []

        def fail_midway():
            with progress_bar(3, "broken") as broken:
                made.append(broken)
                broken.update(1)
                raise ValueError("midway")

        with pytest.raises(ValueError, match="midway"):
            fail_midway()
        assert (made[0].updates, made[0].closed) == ([1], 1)
    with SilentProgress(total=2) as silent:
        silent.update(2)
    assert silent.closed
    assert silent.n == 2
