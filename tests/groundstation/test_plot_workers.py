"""plot_workers: the figures drawn by processes started before the run was over, the same files
as drawn inline; a worker that fails or never answers is said, and the plots drawn here instead."""

import signal
import sys

import pytest

from groundstation.app import plot_workers, plots, rundir
from synthetic_run import make_run


def _pngs(run):
    return sorted(p.name for p in (run / "plots").glob("*.png"))


def test_the_shares_cover_every_figure_once():
    for count in range(1, len(plot_workers.SHARES) + 1):
        shares = plot_workers.PlotWorkers(count).shares()
        assert len(shares) == count
        assert sorted(f for s in shares for f in s) == sorted(plots.FIGURES)


def test_workers_started_before_the_run_exists_draw_all_three(tmp_path):
    workers = plot_workers.PlotWorkers(2)
    try:
        workers.start()  # as at the flight's start: the run directory's files come later
        procs = list(workers.procs)
        run = make_run(tmp_path / "run")
        written, notes = workers.draw(run)
        assert all(p.returncode == 0 for p in procs)  # each answered and exited
    finally:
        workers.close()
    assert sorted(p.name for p in written) == ["error.png", "force.png", "topview.png"]
    assert _pngs(run) == ["error.png", "force.png", "topview.png"]
    assert notes == []


def test_notes_come_back_from_the_workers(tmp_path):
    run = make_run(tmp_path / "run", with_true=False, with_map=False)
    workers = plot_workers.PlotWorkers(2)
    try:
        workers.start()
        _, notes = workers.draw(run)
    finally:
        workers.close()
    inline = []
    plots.write_plots(make_run(tmp_path / "inline", with_true=False, with_map=False), inline)
    assert sorted(n.replace(str(tmp_path / "run"), "RUN") for n in notes) == \
        sorted(n.replace(str(tmp_path / "inline"), "RUN") for n in inline)


def test_a_figure_that_cannot_be_drawn_is_the_workers_answer(tmp_path):
    workers = plot_workers.PlotWorkers(1)
    try:
        workers.start()
        with pytest.raises(RuntimeError, match="no such run directory") as info:
            workers.draw(tmp_path / "missing")
        assert not isinstance(info.value, plot_workers.PlotWorkerError)
    finally:
        workers.close()


def test_a_worker_that_dies_is_drawn_for_here(tmp_path):
    run = make_run(tmp_path / "run")
    said = []
    workers = plot_workers.PlotWorkers(1, command=[sys.executable, "-c", "import sys; sys.stdin.readline(); sys.exit(7)"])
    try:
        workers.start()
        rundir.write_plots(run, said.append, workers)
    finally:
        workers.close()
    assert any("exited 7 without an answer" in s and "drawing here" in s for s in said)
    assert _pngs(run) == ["error.png", "force.png", "topview.png"]


def test_a_worker_that_never_answers_times_out_and_is_stopped(tmp_path):
    run = make_run(tmp_path / "run")
    workers = plot_workers.PlotWorkers(1, command=[sys.executable, "-c", "import time; time.sleep(60)"])
    workers.start()
    proc = workers.procs[0]
    try:
        with pytest.raises(plot_workers.PlotWorkerError, match="no answer in 0.5 s"):
            workers.draw(run, timeout_s=0.5)
    finally:
        workers.close()
    assert proc.poll() is not None  # killed by close
    assert workers.procs == []


def test_a_worker_whose_input_closes_without_a_request_exits():
    # the ground station died, or closed the pipe: the worker ends by itself
    workers = plot_workers.PlotWorkers(1)
    workers.start()
    proc = workers.procs[0]
    try:
        proc.stdin.close()
        assert proc.wait(timeout=60) == 0
    finally:
        workers.close()


def test_close_kills_a_worker_never_asked_to_draw_rather_than_wait_for_it():
    # a worker still importing (here: one that reads its input only after 1 s, within the stop
    # timeout, then exits 0) holds nothing; an aborted flight's exit must not wait for it
    workers = plot_workers.PlotWorkers(2, command=[sys.executable, "-c",
                                                   "import sys, time; time.sleep(1); sys.stdin.read()"])
    workers.start()
    procs = list(workers.procs)
    workers.close()
    assert [p.returncode for p in procs] == [-signal.SIGKILL, -signal.SIGKILL]
    assert workers.procs == []


def test_an_unknown_figure_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown figure 'map'"):
        plots.write_plots(make_run(tmp_path / "run"), [], ("map",))
