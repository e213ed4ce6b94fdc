"""The output worker (sim/output/output_worker.py): the recording and plots written in a child
process are the ones written in-process; its wire format keeps values, dtypes and memory order;
failures in the child are reported; a parent that goes away leaves a valid recording."""

from __future__ import annotations

import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from localization.geometry import CameraIntrinsics, R_body_from_vehicle, R_cam_from_ned
from sim.output.output_worker import _LEN, OutputWorker, OutputWorkerError, _frame

RERUN = Path(sys.executable).parent / "rerun"
TARGET = np.array([30.0, -20.0, 0.0])
FILTERS = ("true_average", "kalman")


def _script(rec, n: int = 60, images: bool = False) -> None:
    """A run's worth of every kind of call, with numpy scalars, F-ordered and read-only arrays,
    covariances and (``images``) camera images: what the loop and the ground station pass.
    ``uavloc run`` sends the images of rendered runs too."""
    rng = np.random.default_rng(3)
    v = np.array([[-100.0, -100.0, 0.0], [100.0, -100.0, 0.0], [100.0, 100.0, -2.0], [-100.0, 100.0, 0.0]])
    rec.log_static_scene(
        TARGET,
        TARGET + np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]),
        terrain_vertices_ned_m=v,
        terrain_faces=np.array([[0, 1, 2], [0, 2, 3]]),
    )
    rec.log_event(0.0, "mission start")
    intr = CameraIntrinsics()
    for k in range(n):
        t = 0.1 * k
        pos = np.frombuffer(np.array([50 * np.cos(t), 50 * np.sin(t), -60.0]).tobytes())  # read-only, as the FDM's
        att = np.array([0.3, 0.02, t + np.pi / 2])
        R_nb = R_body_from_vehicle(*att)[0].T  # a transposed (F-ordered) view
        rec.log_uav(t, pos, R_nb, np.float64(13.0 + 0.01 * k), 60.0, (1.0, -0.5, 0.0))
        rec.log_gimbal(t, np.array([1.4, 0.6]), np.array([1.41, 0.61]))
        if k % 2 == 0:
            img = rng.integers(0, 256, (intr.height_px, intr.width_px, 3), dtype=np.uint8) if k % 10 == 0 and images else None
            rec.log_camera(
                t, pos, R_cam_from_ned(att, np.array([1.4, 0.6]))[0].T, intr, img, None if k % 6 == 0 else (320.0 + k, 240.0 - k)
            )
        if k >= 5:
            raw = TARGET + np.append(rng.normal(0, 5, 2), 0.0)
            P = np.array([[4.0 + k, 0.5], [0.5, 3.0]])
            rec.log_estimates(
                t,
                raw,
                np.float64(75.0 + k),
                {f: raw[:2] for f in FILTERS},
                {"raw": np.float64(np.hypot(*(raw - TARGET)[:2])), "kalman": 0.1 * k, "true_average": None},
                used=k % 7 != 0,
                covariances={"kalman": P},
            )
            P[0, 0] = 1e9  # changed after the call: must not reach the recording
        rec.log_orbit(t, (0.0, 0.0) if k < 30 else (3.0, -2.0), 50.0, 60.0)


def _recorder_kwargs() -> dict:
    return dict(recording_id="test", image_every_n=2, jpeg_quality=80, home_lat_lon_alt=(40.2338, -111.6585, 1387.0))


def test_wire_format_keeps_what_numpy_pickling_keeps():
    values = [
        np.arange(6.0).reshape(2, 3),
        np.asfortranarray(np.arange(6.0).reshape(2, 3)),
        np.arange(12.0).reshape(3, 4)[:, ::2],
        np.frombuffer(np.arange(3.0).tobytes()),
        np.array(2.5),
        np.zeros((0, 2)),
        np.arange(4, dtype=np.int32),
        np.array([True, False]),
        np.float32(1.25),
        np.float64(-0.1),
        np.int64(7),
        np.bool_(True),
        np.arange(3, dtype=">f8"),
        {"a": [np.float64(np.nan), None, (1, "x")]},
    ]
    for v in values:
        got = pickle.loads(_frame("x", v)[_LEN.size :])[1]
        ref = pickle.loads(pickle.dumps(v))  # numpy's own pickling: the second implementation
        if isinstance(v, dict):
            assert repr(got) == repr(ref)
            assert type(got["a"][0]) is np.float64
            continue
        assert type(got) is type(ref)
        assert got.dtype == np.asarray(v).dtype and np.shape(got) == np.shape(ref)
        np.testing.assert_array_equal(got, ref)
        if isinstance(v, np.ndarray):
            assert got.flags.c_contiguous == ref.flags.c_contiguous
            assert got.flags.f_contiguous == ref.flags.f_contiguous
            assert got.flags.writeable


@pytest.mark.parametrize("images", [False, True])
def test_recording_written_by_the_worker_is_the_in_process_one(tmp_path, images):
    """With ``images``: every other image is stored; the others reach the child as a placeholder
    (RemoteRecorder counts them as Recorder does, ``stores_image``) and must not change the file."""
    from sim.output.recording import Recorder

    local = tmp_path / "local.rrd"
    with Recorder(local, **_recorder_kwargs()) as rec:
        _script(rec, images=images)
    remote = tmp_path / "remote.rrd"
    with OutputWorker(recording=True, plots=False) as w:
        rec = w.recorder(remote, **_recorder_kwargs())
        _script(rec, images=images)
        rec.close()
        assert rec.closed and remote.stat().st_size > 0  # final when close returns
    # rerun's batcher cuts chunks next to images as rows reach its thread (in-process recordings
    # repeat chunk for chunk; the worker's timing differs), so with images they are compared as
    # data (--unordered), not chunk by chunk
    how = ["--unordered"] if images else []
    same = subprocess.run([str(RERUN), "rrd", "compare", *how, str(local), str(remote)], capture_output=True, timeout=120)
    assert same.returncode == 0, same.stderr
    other = tmp_path / "other.rrd"
    with Recorder(other, **_recorder_kwargs()) as rec:
        _script(rec, n=59, images=images)
    diff = subprocess.run([str(RERUN), "rrd", "compare", *how, str(local), str(other)], capture_output=True, timeout=120)
    assert diff.returncode != 0  # the comparison can fail


def _samples(n: int = 80) -> tuple[list[dict], list[str]]:
    from sim.output.run_folder import columns

    cols = columns(list(FILTERS))
    rng = np.random.default_rng(1)
    rows = []
    for k in range(n):
        row = {c: float(rng.normal()) for c in cols}
        row.update(
            t_s=10.0 + 0.2 * k,
            used=bool(k % 5),
            true_north_m=TARGET[0],
            true_east_m=TARGET[1],
            est_north_m=TARGET[0] + rng.normal(0, 4),
            est_east_m=TARGET[1] + rng.normal(0, 4),
            err_m=abs(rng.normal(0, 4)),
        )
        for f in FILTERS:
            row[f"{f}_north_m"], row[f"{f}_east_m"] = TARGET[0] + 3 / (k + 1), TARGET[1] - 2 / (k + 1)
            row[f"{f}_err_m"] = 4 / (k + 1)
        rows.append(row)
    return rows, cols


@pytest.mark.slow  # matplotlib imported twice, ~5-10 s
def test_plots_drawn_by_the_worker_are_the_in_process_ones(tmp_path):
    from types import SimpleNamespace

    from sim.output.plots import plot_run
    from sim.output.run_folder import samples_frame

    rows, _ = _samples()
    result = SimpleNamespace(samples=rows, estimator_names=list(FILTERS))
    local = plot_run(samples_frame(result), list(FILTERS), tmp_path / "local", title="t")
    with OutputWorker(recording=False, plots=True) as w:
        w.plot_run(result, tmp_path / "remote", title="t")
        w.wait()
        for p in local:
            assert (tmp_path / "remote" / p.name).read_bytes() == p.read_bytes()


def test_a_failing_call_is_reported_at_close(tmp_path):
    with OutputWorker(recording=True, plots=False) as w:
        rec = w.recorder(tmp_path / "r.rrd", recording_id="x")
        rec.log_uav(0.0, np.zeros(2), np.eye(3), 13.0, 60.0, np.zeros(3))  # a 2-vector position
        with pytest.raises(OutputWorkerError, match="recording: ValueError"):
            rec.close()
    with pytest.raises(ValueError, match="image_every_n"):
        OutputWorker.recorder(None, tmp_path / "r2.rrd", image_every_n=0)


def test_a_dead_worker_is_reported_not_waited_for(tmp_path):
    w = OutputWorker(recording=False, plots=False)
    w._proc.kill()
    w._proc.wait()
    rec = w.recorder(tmp_path / "r.rrd")
    with pytest.raises(OutputWorkerError, match="exited early"):
        for k in range(5000):  # until the queued frames reach the closed pipe
            rec.log_event(float(k), "x" * 100)
        rec.close()
    with pytest.raises(OutputWorkerError):
        w.close()


def test_when_the_parent_goes_away_the_recording_is_kept(tmp_path):
    from sim.output.recording import read_recording

    path = tmp_path / "r.rrd"
    w = OutputWorker(recording=True, plots=False)
    rec = w.recorder(path, recording_id="x")
    for k in range(30):
        rec.log_gimbal(0.1 * k, np.array([1.0, 0.5]), np.array([1.0, 0.5]))
    w.send("call", ("flush", (), {}), now=True)
    w._proc.stdin.close()  # as if the parent died: end of input without close
    assert w._proc.wait(timeout=60) == 0
    assert read_recording(path, static=False)["plots/gimbal/az_deg"] == 30
    proc = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_plot_columns_without_pandas_are_what_pandas_makes_of_the_rows():
    """The worker draws from columns_from_rows (no pandas import); pandas' frame of the same rows is
    the second implementation: the same dtype kind and the same values, NaN where a cell is missing."""
    import pandas as pd

    from sim.output.plots import columns_from_rows

    rows, cols = _samples(30)
    for k in (0, 7, 29):  # missing cells, as an estimator without an estimate leaves them
        rows[k]["true_average_north_m"] = None
        rows[k]["kalman_err_m"] = float("nan")
    got = columns_from_rows(rows, cols)
    want = pd.DataFrame(rows, columns=cols)
    assert list(got) == cols
    for c in cols:
        w = want[c].to_numpy()
        assert got[c].dtype.kind == w.dtype.kind, c
        np.testing.assert_array_equal(got[c], w)


def test_the_scene_sent_to_the_worker_is_recorded_as_the_in_process_meshes(tmp_path):
    """``log_scene``: the RemoteRecorder pickles the Scene (without its mesh caches) and the child
    builds the meshes; the recording is the in-process one, whose meshes the parent built (and
    cached) first."""
    from sim.output.recording import Recorder
    from sim.scene import load_scene

    scene = load_scene("flat_field")
    scene.terrain_mesh()  # caches filled in the parent: they must not travel, nor matter
    local, remote = tmp_path / "local.rrd", tmp_path / "remote.rrd"
    with Recorder(local, **_recorder_kwargs()) as rec:
        rec.log_scene(scene, scene.target.center_ned_m, (40.2338, -111.6585, 1387.0))
        rec.log_event(0.0, "mission start")
    with OutputWorker(recording=True, plots=False) as w:
        rec = w.recorder(remote, **_recorder_kwargs())
        rec.log_scene(scene, scene.target.center_ned_m, (40.2338, -111.6585, 1387.0))
        rec.log_event(0.0, "mission start")
        rec.close()
    assert len(pickle.dumps(scene)) < 1_000_000  # the caches (2 MB here) stay behind
    same = subprocess.run([str(RERUN), "rrd", "compare", str(local), str(remote)], capture_output=True, timeout=120)
    assert same.returncode == 0, same.stderr


def test_the_two_plots_drawn_at_once_are_plot_runs_and_a_failure_in_the_copy_is_reported(tmp_path, monkeypatch):
    from sim.output import plots
    from sim.output.output_worker import _plot_both

    rows, names = _samples()
    cols = plots.columns_from_rows(rows, names)
    _plot_both(cols, list(FILTERS), tmp_path / "both", "t")
    for p in plots.plot_run(cols, list(FILTERS), tmp_path / "one", title="t"):
        assert (tmp_path / "both" / p.name).read_bytes() == p.read_bytes()

    def boom(*a, **k):
        raise OSError("no space left")

    monkeypatch.setitem(plots.PLOTS, "convergence.png", boom)  # the figure the forked copy draws
    with pytest.raises(RuntimeError, match="drawing convergence.png failed"):
        _plot_both(cols, list(FILTERS), tmp_path / "bad", "t")
    assert (tmp_path / "bad" / "estimates.png").is_file()


def test_the_frames_queued_by_one_pickler_are_each_frames_own_pickle():
    """OutputWorker.send pickles every frame with one Pickler into one buffer: the bytes are those of
    _frame (one pickle per frame, arrays by value); a payload that does not pickle leaves the frames
    before it whole and is refused."""
    from sim.output.output_worker import _frame

    w = OutputWorker(recording=False, plots=False)
    try:
        a = np.arange(6.0).reshape(2, 3)
        calls = [("call", ("log_uav", (0.5, a, a.T, 13.0), {})), ("call", ("log_event", (1.0, "x"), {"level": "INFO"})), ("flush", None)]
        for op, payload in calls:
            w.send(op, payload)
        expect = b"".join(_frame(op, payload) for op, payload in calls)
        assert w._buf.getvalue() == expect
        with pytest.raises(Exception):
            w.send("call", ("log_event", (lambda: 0,), {}))
        assert w._buf.getvalue() == expect
    finally:
        w.close()


def test_an_interrupt_while_a_frame_is_queued_leaves_no_half_frame():
    """Ctrl-C can land anywhere in OutputWorker.send: in the pickling, or after it and before the
    frame's length is written. The buffer keeps whole frames only (a frame of length 0 made the child
    fail with 'Ran out of input' when the interrupted run then closed its recording)."""
    import io

    from sim.output.output_worker import _Pickler, _frame

    class Interrupting(io.BytesIO):
        armed = False

        def getbuffer(self):  # where the length is written, after the pickle
            if self.armed:
                self.armed = False
                raise KeyboardInterrupt
            return super().getbuffer()

    w = OutputWorker(recording=False, plots=False)
    try:
        w._buf = Interrupting()
        w._pickler = _Pickler(w._buf, protocol=pickle.HIGHEST_PROTOCOL)
        w.send("flush", None)
        whole = w._buf.getvalue()
        assert whole == _frame("flush", None)
        w._buf.armed = True
        with pytest.raises(KeyboardInterrupt):
            w.send("call", ("log_event", (1.0, "x"), {}))
        assert w._buf.getvalue() == whole
        w.send("flush", None)  # and the stream goes on
        assert w._buf.getvalue() == whole + _frame("flush", None)
    finally:
        w.close()


def test_a_rendered_flight_recorded_by_the_worker_is_the_in_process_recording(tmp_path):
    """uavloc run records rendered runs in the worker too (images through shared slots, partial frames
    chosen by the worker's stores_image count, the estimators' covariances computed there): the same
    flight recorded in this process and by the worker gives the same recording, compared as data, and
    the same samples."""
    from sim.config.scenario import load_scenario
    from sim.loop import run_scenario
    from sim.output.recording import Recorder, read_recording

    scn = load_scenario("ideal", ["duration_s=6"])
    kw = dict(image_every_n=scn.logging.image_every_n, jpeg_quality=scn.logging.jpeg_quality)
    local, remote = tmp_path / "local.rrd", tmp_path / "remote.rrd"
    with Recorder(local, **kw) as rec:
        a = run_scenario(scn, render=True, recorder=rec)
    with OutputWorker(recording=True, plots=False) as w:
        rec = w.recorder(remote, mirror_covariances=True, **kw)  # as uavloc run records a rendered run
        b = run_scenario(scn, render=True, recorder=rec)
        rec.close()
    assert a.samples == b.samples and a.detections == b.detections > 10
    assert read_recording(remote, static=False) == read_recording(local, static=False)
    assert remote.stat().st_size > 100_000  # its stored JPEG images (6 of about 40 kB) made it through the pipe
    same = subprocess.run([str(RERUN), "rrd", "compare", "--unordered", str(local), str(remote)], capture_output=True, timeout=120)
    assert same.returncode == 0, same.stderr


def test_image_slots_hand_each_image_over_once_and_are_reused_when_copied_out():
    """The shared ring's protocol, both sides in this process: an image put is the image unpickled; a
    full ring refuses (the image then goes through the pipe) until the child has copied one out; a
    slot written again does not change an image already copied out; too large an image is refused."""
    import mmap

    from sim.output import output_worker as ow

    slots = ow._ImageSlots.create()
    if slots is None:
        pytest.skip("no memfd here: every image goes through the pipe")
    img_bytes = 3 * mmap.PAGESIZE
    slots.close()
    slots = ow._ImageSlots(capacity=ow._ImageSlots.HEADER + 3 * img_bytes)
    try:
        ow._map_slots(slots.fd, slots.capacity)
        rng = np.random.default_rng(0)
        imgs = [rng.integers(0, 256, (img_bytes // 3 // 16, 16, 3), dtype=np.uint8) for _ in range(5)]
        refs = [slots.put(im) for im in imgs[:3]]
        assert all(isinstance(r, ow._SlotImage) for r in refs) and slots.n_slots == 3
        assert slots.put(imgs[3]) is None  # full: the child has copied none out
        first = pickle.loads(pickle.dumps(refs[0]))
        np.testing.assert_array_equal(first, imgs[0])
        assert slots.copied == 1
        ref3 = slots.put(imgs[3])  # slot 0 again
        assert ref3 is not None and ref3.offset == refs[0].offset
        np.testing.assert_array_equal(first, imgs[0])  # the copy out is the child's own
        for r, im in zip(refs[1:] + [ref3], imgs[1:4]):
            np.testing.assert_array_equal(pickle.loads(pickle.dumps(r)), im)
        assert slots.copied == 4
        assert slots.put(np.zeros((img_bytes + 1,), np.uint8)) is None  # larger than a slot
        assert slots.put(np.array([None, 1], dtype=object)) is None
    finally:
        mm = ow._CHILD_SLOTS[0] if ow._CHILD_SLOTS else None
        ow._CHILD_SLOTS.clear()  # (its counter's view first: then the mapping can close)
        if mm is not None:
            mm.close()
        slots.close()


@pytest.mark.parametrize("how", ["slots", "full", "pipe"])
def test_stored_images_through_shared_slots_or_the_pipe_make_the_same_recording(tmp_path, how):
    """The same calls recorded by workers whose stored images went through shared slots, through the
    pipe because the ring has no room (one slot: never used), or through the pipe by choice: the same
    recording as in this process."""
    from sim.output import output_worker as ow
    from sim.output.recording import Recorder

    local = tmp_path / "local.rrd"
    with Recorder(local, **_recorder_kwargs()) as rec:
        _script(rec, images=True)
    remote = tmp_path / "remote.rrd"
    with OutputWorker(recording=True, plots=False, image_slots=how != "pipe") as w:
        if how == "full" and w._slots is not None:
            w._slots.capacity = ow._ImageSlots.HEADER + 1_500_000  # room for one 0.9 MB image: never used
        rec = w.recorder(remote, **_recorder_kwargs())
        _script(rec, images=True)
        rec.close()
        if how == "slots":
            if w._slots is None:
                pytest.skip("no memfd here: every image goes through the pipe")
            assert w._slots.sent == 3 and w._slots.copied == 3  # the 3 stored images (of 6 sent)
        elif w._slots is not None:
            assert w._slots.sent == 0
    same = subprocess.run([str(RERUN), "rrd", "compare", "--unordered", str(local), str(remote)], capture_output=True, timeout=120)
    assert same.returncode == 0, same.stderr


def test_covariances_mirrored_in_the_worker_are_the_in_process_ones(tmp_path, monkeypatch):
    """The built-in estimators' per-frame covariances, computed in the child by replicas of their
    consider terms (the changes sent each frame), make the recording the in-process one (thesis_orbit
    declares its error model: every point filter's covariance is its consider terms'). The flying
    process then sums its own terms only at the end, as an unrecorded run does: the same final
    covariances, bit for bit, as without a recording."""
    from sim.config.scenario import load_scenario
    from sim.loop import run_scenario
    from sim.output import output_worker as ow
    from sim.output.recording import Recorder

    scn = load_scenario("thesis_orbit", ["duration_s=25"])
    tokens = []
    real = ow._MirroredCovariance.__init__

    def counted(self, key, changes, consider, value):
        tokens.append(consider)
        real(self, key, changes, consider, value)

    monkeypatch.setattr(ow._MirroredCovariance, "__init__", counted)
    local, remote = tmp_path / "local.rrd", tmp_path / "remote.rrd"
    with Recorder(local) as rec:
        a = run_scenario(scn, render=False, recorder=rec)
    with OutputWorker(recording=True, plots=False) as w:
        rec = w.recorder(remote, mirror_covariances=True)
        b = run_scenario(scn, render=False, recorder=rec)
        rec.close()
    bare = run_scenario(scn, render=False)
    assert a.samples == b.samples == bare.samples and a.detections > 50
    assert sum(tokens) > 3 * 50  # four estimators a frame, their consider terms' covariance all but at the start
    same = subprocess.run([str(RERUN), "rrd", "compare", str(local), str(remote)], capture_output=True, timeout=120)
    assert same.returncode == 0, same.stderr
    assert b.final_covariances == bare.final_covariances  # summed once at the end, as without a recording
    P_a, P_b = (np.array(x.final_covariances["kalman"]) for x in (a, b))
    np.testing.assert_allclose(P_b, P_a, rtol=1e-12)  # summed frame by frame in process: rounding apart


_SPY_SERIALS = iter(range(1 << 30))


class _CovarianceSpy:
    """An active recorder that keeps each frame's covariances; ``mirror``: as the output worker's, the
    estimators' tokens turned into covariances through a pickle (the child's side, in this process)."""

    active = True

    def __init__(self, mirror: bool):
        from sim.output import output_worker as ow

        self.frames: list[dict] = []
        self.mirrors_covariances = mirror
        if mirror:
            self._serial = ("spy", next(_SPY_SERIALS))
            self.mirror_covariance = lambda name, est, t_s: ow.RemoteRecorder.mirror_covariance(self, name, est, t_s)

    def log_estimates(self, *args, covariances=None, **kwargs):
        self.frames.append(pickle.loads(pickle.dumps(covariances)))

    def __getattr__(self, name):
        if name.startswith("log_") or name in ("close", "flush", "stores_image"):
            return lambda *a, **k: True
        raise AttributeError(name)


@pytest.mark.parametrize("scenario", ["thesis_orbit", "crosswind", "kestrel_2005"])
def test_mirrored_covariances_are_the_estimators_own_bit_for_bit(scenario):
    """Frame by frame, every estimator's covariance as the child computes it from the changes (its
    replica) is the one the estimator computes itself, to the last bit; the windowed moving average,
    the Kalman filter's prior, a wind-corrected heading and the fallbacks before the first sample
    included."""
    from sim.config.scenario import load_scenario
    from sim.loop import run_scenario

    scn = load_scenario(scenario, ["duration_s=40"])
    own, mirrored = _CovarianceSpy(mirror=False), _CovarianceSpy(mirror=True)
    a = run_scenario(scn, render=False, recorder=own)
    b = run_scenario(scn, render=False, recorder=mirrored)
    assert a.samples == b.samples and len(own.frames) == len(mirrored.frames) > 100
    n_matrices = 0
    for fa, fb in zip(own.frames, mirrored.frames):
        assert fa.keys() == fb.keys()
        for name in fa:
            if fa[name] is None:
                assert fb[name] is None
                continue
            assert np.asarray(fb[name]).tobytes() == np.asarray(fa[name]).tobytes(), name
            n_matrices += 1
    assert n_matrices > 3 * len(own.frames)


def test_a_replica_follows_an_estimator_through_a_reset_and_reports_what_it_cannot_follow():
    """Observations of a flown run fed to three point filters that note their changes; after every
    update, and through a reset half-way, the replica's covariance is the estimator's own to the last
    bit. A change the replica does not know is reported (at the recording's close), not raised."""
    import localization.estimators.base as base
    from localization.estimators.filters import KalmanFilter, MovingAverage, TrueAverage
    from sim.config.scenario import load_scenario
    from sim.loop import run_scenario
    from sim.output import output_worker as ow

    seen: list = []
    real = base.PointFilterEstimator._consider_update

    def spy(self, obs):
        if not seen or seen[-1] is not obs:
            seen.append(obs)
        return real(self, obs)

    base.PointFilterEstimator._consider_update = spy
    try:
        run_scenario(load_scenario("thesis_orbit", ["duration_s=30"]), render=False)
    finally:
        base.PointFilterEstimator._consider_update = real
    assert len(seen) > 100
    for make in (TrueAverage, lambda: MovingAverage(window=20), KalmanFilter):
        est, replica = base.PointFilterEstimator(make()), base.ConsiderReplica()
        est.journal_consider()
        checked = 0
        for i, obs in enumerate(seen[:120]):
            if i == 60:
                est.reset()
            est.update(obs)
            changes, consider, value = est.covariance_mirror(obs.t_s)
            replica.apply(pickle.loads(pickle.dumps(changes)))  # through a pickle, as to the child
            own = est.covariance(obs.t_s)
            if consider:
                assert replica.covariance().tobytes() == np.asarray(own).tobytes()
                checked += 1
            else:
                assert (value is None and own is None) or np.array_equal(value, own)
        assert checked > 100
    assert ow._mirrored_covariance((0, "bad"), [("nonsense",)], True, None) is None
    assert ow._MIRROR_ERRORS and "'bad'" in ow._MIRROR_ERRORS[0]
    ow._MIRROR_ERRORS.clear()


def test_per_run_constants_go_once_then_by_key_and_a_refused_frame_keys_nothing(monkeypatch):
    """The worker's pickler interns the error model, camera and mount: the first frame holding one
    carries it whole, later frames a key (smaller), and the child (frames read in order) gets equal
    objects, the same one each time. A frame that fails part-way after introducing a key is refused
    and the key is forgotten: the next frame carries the object whole again."""
    import sim.output.output_worker as ow
    from localization.consider import ErrorModel
    from localization.geometry import MountGeometry

    model = ErrorModel(gps_white_ne_m=(2.0, 2.0), attitude_white_rad=(0.01, 0.02, 0.03))
    intr = CameraIntrinsics(fx_px=480.0)
    mount = MountGeometry()
    monkeypatch.setattr(ow, "_INTERNED", {})  # a fresh child
    w = OutputWorker(recording=False, plots=False)
    try:

        def frames_sent() -> list[bytes]:
            data, out, pos = w._buf.getvalue(), [], 0
            while pos < len(data):
                (n,) = _LEN.unpack_from(data, pos)
                out.append(data[pos + _LEN.size : pos + _LEN.size + n])
                pos += _LEN.size + n
            return out

        with pytest.raises(Exception):
            w.send("call", ("log_event", (model, lambda: 0), {}))  # keys the model, then fails
        assert frames_sent() == []
        for t in (1.0, 2.0, 3.0):
            w.send("call", ("log_estimates", (t, model, intr, mount, [model]), {}))
        first, second, third = frames_sent()
        assert len(second) == len(third) < len(first) - len(pickle.dumps(model)) // 2
        got = [pickle.loads(f)[1][1] for f in (first, second, third)]  # in order, as the child reads them
        for t, (t_got, m, i, mt, ms) in zip((1.0, 2.0, 3.0), got):
            assert t_got == t and m == model and i == intr and mt == mount and ms[0] is m
        assert got[1][1] is got[0][1] and got[2][2] is got[0][2]
        ow._INTERNED.clear()
        with pytest.raises(KeyError):  # (a later frame alone does not carry it)
            pickle.loads(second)
    finally:
        w.close()


class _Calls:
    """A stand-in for the child's Recorder: keeps each call's name and arguments."""

    def __init__(self) -> None:
        self.calls: list = []

    def __getattr__(self, name):
        return lambda *a, **k: self.calls.append((name, a, k))


def _as_recorder_reads(x):
    """An argument as the Recorder reads it: arrays as ``np.asarray(x, dtype=float)`` (flattened), else itself."""
    if x is None or isinstance(x, (float, int, np.floating, np.integer)):
        return x
    return np.asarray(x, dtype=float).ravel()


def test_calls_sent_as_numbers_are_rebuilt_as_the_recorder_reads_the_originals():
    """log_uav, log_gimbal, log_orbit and log_camera without a stored image go as plain numbers
    (OutputWorker.send_flat); the child's rebuilt call gives the Recorder the same numbers, of the
    same shapes, as the original arguments (read-only, F-ordered, tuples, numpy scalars); the
    intrinsics become Recorder's own six numbers. Arguments that do not convert go as the call."""
    import sim.output.output_worker as ow

    sent: list = []

    class Worker:  # what RemoteRecorder needs of an OutputWorker: the frames it would write
        def send(self, op, payload=None, now=False):
            sent.append((op, pickle.loads(pickle.dumps(payload))))

        def send_flat(self, name, values):
            sent.append(("flat", pickle.loads(pickle.dumps((name, values)))))

        def image_ref(self, img):
            return img

    rec = ow.RemoteRecorder.__new__(ow.RemoteRecorder)
    rec.__dict__.update(path=Path("x.rrd"), _worker=Worker(), _closed=False, _image_every_n=2, _images_seen=0, _orbit_key=None)
    rec.__dict__.update(_intr_obj=None, _intr_tuple=())
    originals: list = []
    real = ow.RemoteRecorder._call

    def keep(self, name, args, kwargs, now=False):
        originals.append(("call", name))
        real(self, name, args, kwargs, now)

    ow.RemoteRecorder._call = keep
    try:
        _script(rec, n=30, images=True)
        pos = np.array([1.0, 2.0, 3.0])
        R = np.asfortranarray(np.arange(9.0).reshape(3, 3))
        intr = CameraIntrinsics(fx_px=512.5)
        calls = [
            ("log_uav", (0.5, pos, R, np.float64(12.5), 60, (0.25, -1.0, 0.0))),
            ("log_gimbal", (np.float64(0.5), (1.0, 0.5), np.array([1.1, 0.6]))),
            ("log_camera", (0.5, pos, R, intr, None, (320.5, 240.25))),
            ("log_camera", (0.6, pos.tolist(), R.T, intr, None, None)),
            ("log_orbit", (0.5, (3.0, -2.0), np.float64(50.0), 60, 73)),
        ]
        for name, args in calls:
            sent.clear()
            getattr(rec, name)(*args)
            ((op, (got_name, values)),) = sent
            assert op == "flat" and got_name == name and all(type(v) in (float, int, bool) for v in values)
            child = _Calls()
            ow._UNFLAT[name](child, values)
            ((n2, a2, k2),) = child.calls
            assert n2 == name and not k2 and len(a2) == len(args)
            for orig, rebuilt in zip(args, a2):
                if isinstance(orig, CameraIntrinsics):
                    assert rebuilt == (orig.fx_px, orig.fy_px, orig.ox_px, orig.oy_px, orig.width_px, orig.height_px)
                    continue
                a, b = _as_recorder_reads(orig), _as_recorder_reads(rebuilt)
                if a is None or not isinstance(a, np.ndarray):
                    assert (a is None and b is None) or (float(a) == float(b))
                else:
                    assert b.dtype == np.float64 and np.array_equal(a, b)
        # what does not convert goes as the call, for the child's Recorder to refuse with its own error
        originals.clear()
        sent.clear()
        rec.log_uav(0.0, np.zeros(2), np.eye(3), 1.0, 2.0, (0.0, 0.0, 0.0))
        rec.log_gimbal(None, (1.0, 0.5), (1.0, 0.5))
        rec.log_camera(0.0, pos, R, (500.0, 500.0, 320.0, 240.0, 640, 480), None, None)  # no fx_px: as given
        assert originals == [("call", "log_uav"), ("call", "log_gimbal"), ("call", "log_camera")]
        assert [op for op, _ in sent] == ["call"] * 3
    finally:
        ow.RemoteRecorder._call = real
