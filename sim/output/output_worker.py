"""A child process that writes a run's recording and plots while the run flies on the other core.

Importing rerun (~0.7 s) and matplotlib (~0.9 s; the plots need no pandas) and logging every sample to rerun
(~2 s of CPU for 240 s of thesis_orbit) cost as much as the flight itself. ``uavloc run`` starts
:class:`OutputWorker` first: the child (``python -m sim.output.output_worker``) imports them
while the parent builds and flies; :class:`RemoteRecorder` (a :class:`sim.roles.Recorder`) pickles each log
call when it is made and streams it to the child, which replays it, in order, into a real
:class:`sim.output.recording.Recorder`; at the end the child draws the plots from the samples.
The same calls with the same arguments make the same recording; the same samples the same PNGs.

The parent never imports rerun, matplotlib or pandas. The child ignores SIGINT/SIGTERM (the
parent handles them and then closes the recording); if the parent dies, the child sees the end
of its input, closes the recording it has (a valid, shorter file) and exits.

Wire format (parent -> child, stdin): frames of an 8-byte little-endian length and a pickle of
``(op, payload)``. Replies (child -> parent, stdout, only for ``close``/``plot``): one pickle
frame ``("ok", None)`` or ``("error", text)``. The frequent fixed-shape calls (``log_uav``,
``log_gimbal``, ``log_orbit``, ``log_camera`` without a stored image: ~7,000 in 240 s) go as
``("flat", (name, numbers))``, their arguments converted to plain numbers as the Recorder reads them
and rebuilt in the child (:data:`_UNFLAT`): ~2-7 us a call here instead of ~9-17 us.

Stored camera images (0.9 MB each at 640 x 480) do not go through the pipe where Linux gives a
memfd: :class:`_ImageSlots`, a ring of image slots in memory both processes map. The parent copies
an image into the next free slot and pickles a small :class:`_SlotImage` in its place; unpickling it
in the child copies the image out and marks the slot free (a counter in the mapping's first page).
An image goes through the pipe as before when no slot is free (the child lags), when it is larger
than a slot, or without a memfd. Through the pipe an image was copied seven times (bytes, buffer,
pipe, reader, frame buffer, pickle, array); through a slot, twice.
"""

from __future__ import annotations

import io
import mmap
import os
import pickle
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

_LEN = struct.Struct("<Q")
_FLUSH_BYTES = 1 << 16  # calls are written to the pipe in blocks of about this size
_PIPE_BYTES = 1 << 20  # pipe buffer asked for (Linux), so that the parent rarely waits for the child


class OutputWorkerError(RuntimeError):
    """The output worker failed (its message and the end of its stderr)."""


def _rebuild_array(data: bytes, dtype: str, shape: tuple, order: str) -> np.ndarray:
    return np.frombuffer(bytearray(data), dtype=np.dtype(dtype)).reshape(shape, order=order)


def _rebuild_scalar(data: bytes, dtype: str):
    return np.frombuffer(data, dtype=np.dtype(dtype))[0]


class _SlotImage:
    """An image in slot ``offset`` of the :class:`_ImageSlots` (the ``seq``-th put there): pickled as the
    call that copies it out in the child (:func:`_slot_image`)."""

    __slots__ = ("offset", "shape", "dtype", "seq")

    def __init__(self, offset: int, shape: tuple, dtype: str, seq: int) -> None:
        self.offset, self.shape, self.dtype, self.seq = offset, shape, dtype, seq

    def __reduce__(self):
        return _slot_image, (self.offset, self.shape, self.dtype, self.seq)


class _ImageSlots:
    """The parent's side of the shared image ring: a memfd of ``capacity`` bytes (its pages allocated
    as they are first written), mapped here and, through the descriptor the child inherits, there.
    Its first page holds the count of images the child has copied out (int64, written only by the
    child); the slots follow, each the size of the first image put, rounded up to pages."""

    HEADER = mmap.PAGESIZE

    def __init__(self, capacity: int = 16 << 20) -> None:
        self.capacity = int(capacity)
        self.fd = os.memfd_create("uavloc-images", os.MFD_CLOEXEC)  # AttributeError/OSError: not here
        try:
            os.ftruncate(self.fd, self.capacity)
            self._mm = mmap.mmap(self.fd, self.capacity)
        except BaseException:
            os.close(self.fd)
            raise
        self._done = np.frombuffer(self._mm, np.int64, 1, 0)
        self.sent = 0  # images put
        self.slot_bytes = 0
        self.n_slots = 0

    @classmethod
    def create(cls) -> _ImageSlots | None:
        """The ring, or None where there is no memfd (not Linux) or it cannot be made."""
        try:
            return cls()
        except (AttributeError, OSError, ValueError):
            return None

    @property
    def copied(self) -> int:
        """Images the child has copied out so far."""
        return int(self._done[0])

    def put(self, img: np.ndarray) -> _SlotImage | None:
        """``img`` copied into the next slot and the reference that stands for it, or None (send the
        image itself): not a plain array of plain numbers, larger than a slot, or no slot free."""
        if type(img) is not np.ndarray or img.dtype.hasobject or not img.size:
            return None
        n = img.nbytes
        if not self.slot_bytes:
            page = mmap.PAGESIZE
            self.slot_bytes = -(-n // page) * page
            self.n_slots = (self.capacity - self.HEADER) // self.slot_bytes
        if n > self.slot_bytes or self.n_slots < 2 or self.sent - self.copied >= self.n_slots:
            return None
        off = self.HEADER + (self.sent % self.n_slots) * self.slot_bytes
        np.frombuffer(self._mm, img.dtype, img.size, off).reshape(img.shape)[...] = img
        ref = _SlotImage(off, img.shape, img.dtype.str, self.sent)
        self.sent += 1
        return ref

    def close(self) -> None:
        self._done = None  # (no view of the mapping may be left for it to close)
        try:
            self._mm.close()
        except BufferError:  # pragma: no cover (a view still held: the mapping goes with the process)
            pass
        os.close(self.fd)


_CHILD_SLOTS: list = []  # the child's side: [mmap, done counter (1,) int64] once mapped (_map_slots)


def _map_slots(fd: int, capacity: int) -> None:
    """The child maps the parent's ring (the inherited descriptor ``fd``)."""
    mm = mmap.mmap(fd, capacity)
    _CHILD_SLOTS[:] = [mm, np.frombuffer(mm, np.int64, 1, 0)]


def _slot_image(offset: int, shape: tuple, dtype: str, seq: int) -> np.ndarray:
    """The image of slot ``offset``, copied out (the parent may reuse the slot as soon as it is counted)."""
    mm, done = _CHILD_SLOTS
    dt = np.dtype(dtype)
    img = np.frombuffer(mm, dt, int(np.prod(shape)), offset).reshape(shape).copy()
    done[0] = seq + 1
    return img


class _MirroredCovariance:
    """A built-in estimator's covariance for the recording, computed in the child: the changes to its
    consider terms since the last frame (:meth:`localization.estimators.base.PointFilterEstimator.covariance_mirror`)
    and either "the consider terms' covariance" or the covariance itself. Unpickled in the child
    (:func:`_mirrored_covariance`) as the covariance, by the child's replica of the estimator's terms."""

    __slots__ = ("key", "changes", "consider", "value")

    def __init__(self, key: tuple, changes: list, consider: bool, value) -> None:
        self.key, self.changes, self.consider, self.value = key, changes, consider, value

    def __reduce__(self):
        return _mirrored_covariance, (self.key, self.changes, self.consider, self.value)


_REPLICAS: dict = {}  # the child's: (recorder serial, estimator name) -> ConsiderReplica
_MIRROR_ERRORS: list = []  # the child's: the first failures of a mirrored covariance (reported at close)


def _mirrored_covariance(key: tuple, changes: list, consider: bool, value):
    """In the child: the estimator ``key``'s replica takes ``changes``; its covariance when ``consider``,
    else ``value``. A failure is kept for the close's reply (the recording then has no ellipse there)."""
    try:
        from localization.estimators.base import ConsiderReplica

        rep = _REPLICAS.get(key)
        if rep is None:
            rep = _REPLICAS[key] = ConsiderReplica()
        rep.apply(changes)
        return rep.covariance() if consider else value
    except Exception as exc:  # noqa: BLE001 (reported at close; the frame's other calls go on)
        if len(_MIRROR_ERRORS) < 3:
            _MIRROR_ERRORS.append(f"the covariance of {key[1]!r}: {type(exc).__name__}: {exc}")
        return None


_INTERNED: dict = {}  # the child's: key -> a per-run constant sent once (_Pickler's interning)
_INTERN_MAX = 4096  # objects a parent's pickler interns at most (then: pickled whole each time)


def _interned_new(key: int, make, args):
    """In the child: build an interned object (its state is applied by pickle after) and keep it."""
    obj = _INTERNED[key] = make(*args)
    return obj


def _interned_ref(key: int):
    return _INTERNED[key]


def _intern_types() -> tuple:
    """The per-run constants every frame's estimates carry (frozen: sent once, then by reference)."""
    from localization.consider import ErrorModel
    from localization.geometry import CameraIntrinsics, MountGeometry

    return ErrorModel, CameraIntrinsics, MountGeometry


class _Pickler(pickle.Pickler):
    """numpy arrays and scalars as (bytes, dtype, shape, order): ~2 us instead of ~20 us each through
    numpy's own reduce; the same values, dtype and memory order (C, or F when only F-contiguous),
    as numpy's pickling gives.

    ``intern=True`` (the worker's own, whose frames the child reads in order): the frozen per-run
    constants of :func:`_intern_types` (the error model, ~2.8 KB, the camera, the mount) go whole in
    the first frame that holds them and as a key in every later one; the keys a frame introduced
    count only once it is sent (:meth:`commit`; :meth:`forget` drops those of a frame not sent)."""

    def __init__(self, file, protocol=None, *, intern: bool = False) -> None:
        super().__init__(file, protocol=protocol)
        self._protocol = pickle.HIGHEST_PROTOCOL if protocol is None or protocol < 0 else protocol
        self._types = _intern_types() if intern else ()
        self._keys: dict[int, tuple[int, object]] = {}  # id -> (key, the object, kept alive so its id stays its own)
        self._new: list[int] = []  # ids keyed in the frame being pickled

    def reducer_override(self, obj):
        if isinstance(obj, np.ndarray) and not obj.dtype.hasobject and type(obj) is np.ndarray:
            order = "F" if obj.flags.f_contiguous and not obj.flags.c_contiguous else "C"
            return _rebuild_array, (obj.tobytes(order), obj.dtype.str, obj.shape, order)
        if isinstance(obj, np.generic) and not isinstance(obj, np.object_) and obj.dtype.kind in "biufc":
            return _rebuild_scalar, (obj.tobytes(), obj.dtype.str)
        if type(obj) in self._types:
            known = self._keys.get(id(obj))
            if known is not None:
                return _interned_ref, (known[0],)
            if len(self._keys) < _INTERN_MAX:
                key = len(self._keys) + 1
                self._keys[id(obj)] = (key, obj)
                self._new.append(id(obj))
                make, args, *rest = obj.__reduce_ex__(self._protocol)
                return (_interned_new, (key, make, args), *rest)
        return NotImplemented

    def commit(self) -> None:
        self._new.clear()

    def forget(self) -> None:
        for i in self._new:
            del self._keys[i]
        self._new.clear()


_NO_LENGTH = b"\0" * _LEN.size  # a frame's length, written once its pickle is


def _frame(op: str, payload) -> bytes:
    f = io.BytesIO()
    f.write(b"\0" * _LEN.size)
    _Pickler(f, protocol=pickle.HIGHEST_PROTOCOL).dump((op, payload))
    data = f.getbuffer()
    data[: _LEN.size] = _LEN.pack(len(data) - _LEN.size)
    return bytes(data)


_NO_REPLY_YET = object()


class OutputWorker:
    """The child process; ``recording`` / ``plots``: what it imports at once (both may be asked later)."""

    def __init__(self, *, recording: bool = True, plots: bool = True, image_slots: bool = True) -> None:
        """``image_slots``: stored images through shared memory where it can (:class:`_ImageSlots`),
        else all through the pipe."""
        import sim

        env = dict(os.environ)
        root = str(Path(sim.__file__).resolve().parents[1])  # the same sim package as the parent's
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self._stderr = tempfile.TemporaryFile()
        imports = ",".join(k for k, on in (("recording", recording), ("plots", plots)) if on) or "none"
        self._slots = _ImageSlots.create() if image_slots and recording else None
        cmd = [sys.executable, "-m", "sim.output.output_worker", imports]
        if self._slots is not None:
            cmd.append(f"--image-slots={self._slots.fd}:{self._slots.capacity}")
        try:
            self._proc = subprocess.Popen(
                cmd,
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=self._stderr,
                env=env,
                pass_fds=() if self._slots is None else (self._slots.fd,),
            )
        except BaseException:
            if self._slots is not None:
                self._slots.close()
            raise
        try:
            import fcntl

            fcntl.fcntl(self._proc.stdin.fileno(), fcntl.F_SETPIPE_SZ, _PIPE_BYTES)
        except (ImportError, AttributeError, OSError):  # not Linux, or above /proc/sys/fs/pipe-max-size
            pass
        # The frames not yet written, pickled by one Pickler into one buffer (its memo cleared after
        # each frame; the per-run constants it interns are the only references across frames)
        self._buf = io.BytesIO()
        self._pickler = _Pickler(self._buf, protocol=pickle.HIGHEST_PROTOCOL, intern=True)
        self._rbuf = bytearray()  # the child's replies read so far (whole frames are taken from it)
        self._dirs: list[Path] = []  # the folders the child writes into (a full disk there ends the wait)
        self._pending = 0  # requests sent whose reply has not been read
        self._closed = False

    # --- sending
    def send(self, op: str, payload=None, *, now: bool = False) -> None:
        """Queue one frame (pickled now, so later changes to the arguments do not reach it)."""
        if self._closed:
            raise OutputWorkerError("the output worker is closed")
        f = self._buf
        start = f.tell()
        try:
            f.write(_NO_LENGTH)
            self._pickler.dump((op, payload))
            end = f.tell()
            with f.getbuffer() as view:
                view[start : start + _LEN.size] = _LEN.pack(end - start - _LEN.size)
            self._pickler.commit()
        except BaseException:  # an argument that does not pickle, or Ctrl-C part-way: no half frame is left
            f.seek(start)
            f.truncate()
            self._pickler.forget()  # (nor a key the child will never have)
            raise
        finally:
            self._pickler.clear_memo()
        if now or end >= _FLUSH_BYTES:
            self._write()

    def send_flat(self, name: str, values: tuple) -> None:
        """Queue the call ``name`` whose arguments are the plain numbers ``values`` (:data:`_UNFLAT`
        rebuilds them in the child): pickled as one tuple, without the frame's pickler and its memo,
        ~4x cheaper than :meth:`send` of the call with its arrays."""
        if self._closed:
            raise OutputWorkerError("the output worker is closed")
        data = pickle.dumps(("flat", (name, values)), pickle.HIGHEST_PROTOCOL)
        f = self._buf
        f.write(_LEN.pack(len(data)))
        f.write(data)
        if f.tell() >= _FLUSH_BYTES:
            self._write()

    def _write(self) -> None:
        if not self._buf.tell():
            return
        try:
            with self._buf.getbuffer() as view:
                self._proc.stdin.write(view)
            self._proc.stdin.flush()
        except (BrokenPipeError, OSError):
            raise self._failure("the output worker exited early") from None
        self._buf.seek(0)
        self._buf.truncate()

    def request(self, op: str, payload=None) -> None:
        """Send ``op``; its reply is read by :meth:`wait`."""
        self.send(op, payload, now=True)
        self._pending += 1

    def wait(self) -> None:
        """Read the replies of every request sent; OutputWorkerError on the first that failed, a
        :class:`sim.output.outdir.DiskFullError` when the disk it writes to is full (the child is ended:
        rerun's writer waits for ever on a full disk)."""
        from sim.output.outdir import disk_full, disk_full_error

        errors = []
        stalled_s = 0.0
        while self._pending:
            rep = self._next_reply(1.0)
            if rep is _NO_REPLY_YET:  # the child works; or is it stuck on a full disk?
                full = [d for d in self._dirs if disk_full(d)]
                stalled_s = stalled_s + 1.0 if full else 0.0
                if stalled_s >= 3.0:
                    self._pending = 0
                    self._proc.kill()
                    raise disk_full_error(full[0], "the recording or the plots")
                continue
            stalled_s = 0.0
            if rep is None:
                self._pending = 0
                raise self._failure("the output worker exited early")
            self._pending -= 1
            if rep[0] != "ok":
                errors.append(rep[1])
        if errors:
            full = [d for d in self._dirs if disk_full(d)]
            if full:
                raise disk_full_error(full[0], "the recording or the plots")
            raise OutputWorkerError("the output worker failed: " + "; ".join(errors))

    def _next_reply(self, timeout_s: float):
        """The next reply, None at the end of the child's output, or ``_NO_REPLY_YET`` after ``timeout_s``
        without a whole one. Read with os.read into a buffer of our own (select sees no hidden buffer)."""
        import select

        fd = self._proc.stdout.fileno()
        while True:
            if len(self._rbuf) >= _LEN.size:
                (n,) = _LEN.unpack(self._rbuf[: _LEN.size])
                if len(self._rbuf) >= _LEN.size + n:
                    data = bytes(self._rbuf[_LEN.size : _LEN.size + n])
                    del self._rbuf[: _LEN.size + n]
                    return pickle.loads(data)
            if not select.select([fd], [], [], timeout_s)[0]:
                return _NO_REPLY_YET
            chunk = os.read(fd, 1 << 16)
            if not chunk:
                return None
            self._rbuf += chunk

    def _failure(self, what: str) -> OutputWorkerError:
        try:
            self._proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        self._stderr.seek(0)
        tail = self._stderr.read().decode("utf-8", "replace").strip().splitlines()[-15:]
        return OutputWorkerError(f"{what} (exit code {self._proc.returncode})" + (":\n" + "\n".join(tail) if tail else ""))

    def close(self) -> None:
        """Wait for every reply, end the child; idempotent."""
        if self._closed:
            return
        try:
            self.wait()
            self.send("exit", now=True)
        finally:
            self._closed = True
            try:
                self._proc.stdin.close()
            except OSError:
                pass
            self._proc.wait()
            self._proc.stdout.close()
            self._stderr.close()
            if self._slots is not None:
                self._slots.close()
                self._slots = None

    def __enter__(self) -> OutputWorker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def image_ref(self, img):
        """What to send for a stored image: a :class:`_SlotImage` (copied into shared memory now), or
        ``img`` itself (through the pipe)."""
        ref = None if self._slots is None else self._slots.put(img)
        return img if ref is None else ref

    # --- what it writes
    def recorder(self, path, *, mirror_covariances: bool = False, **kwargs) -> RemoteRecorder:
        """A Recorder writing ``path`` in the child: ``kwargs`` are :class:`Recorder`'s.
        ``mirror_covariances``: the built-in estimators' per-frame covariances are computed in the child
        (:meth:`RemoteRecorder.mirror_covariance`). It takes them off the flying process; but the child
        then has more to do, so it pays only where the child has time to spare (a rendered run: the
        flight takes 4x longer than the child's replay); a ``--no-render`` run would wait for it."""
        rec = RemoteRecorder(self, path, mirror_covariances=mirror_covariances, **kwargs)  # (its arguments checked first)
        self._dirs.append(Path(path).parent)
        return rec

    def plot_run(self, result, out_dir, title: str = "") -> None:
        """Request estimates.png and convergence.png from ``result``'s samples (as
        ``plot_run(samples_frame(result), ...)``); done, or failed, at :meth:`wait`."""
        from sim.output.plots import columns_from_rows
        from sim.output.run_folder import sample_columns

        self._dirs.append(Path(out_dir))
        # As columns of arrays: ~1 ms through the pipe, where the rows (dicts) took ~40 ms to pickle here
        # and as long to unpickle there, while the parent waits for the plots.
        cols = columns_from_rows(result.samples, sample_columns(result))
        self.request("plot", (cols, list(result.estimator_names), str(out_dir), title))


_NOT_STORED = np.zeros((1, 1, 3), np.uint8)  # stands for an image the recording counts but does not store
_F8 = np.dtype(np.float64)


def _floats(x, n: int) -> list:
    """The ``n`` floats of ``x`` as the child's Recorder reads it (``np.asarray(x, dtype=float)``,
    flattened in C order); ValueError for another size, TypeError for no numbers."""
    a = x if type(x) is np.ndarray and x.dtype == _F8 else np.asarray(x, dtype=float)
    if a.size != n:
        raise ValueError(f"expected {n} numbers, got shape {a.shape}")
    return a.ravel().tolist()


def _unflat_uav(rec, v: tuple) -> None:
    rec.log_uav(v[0], np.array(v[1:4]), np.array(v[4:13]).reshape(3, 3), v[13], v[14], np.array(v[15:18]))


def _unflat_gimbal(rec, v: tuple) -> None:
    rec.log_gimbal(v[0], np.array(v[1:3]), np.array(v[3:5]))


def _unflat_camera(rec, v: tuple) -> None:
    image = _NOT_STORED if v[19] else None
    det = np.array(v[20:22]) if len(v) > 20 else None
    rec.log_camera(v[0], np.array(v[1:4]), np.array(v[4:13]).reshape(3, 3), v[13:19], image, det)


def _unflat_orbit(rec, v: tuple) -> None:
    rec.log_orbit(v[0], np.array(v[1:3]), v[3], v[4], v[5])


# The child's: a call sent as plain numbers (OutputWorker.send_flat) -> the same call with its arrays
_UNFLAT = {"log_uav": _unflat_uav, "log_gimbal": _unflat_gimbal, "log_camera": _unflat_camera, "log_orbit": _unflat_orbit}


class RemoteRecorder:
    """A :class:`sim.roles.Recorder` whose calls are replayed into a Recorder in the child.

    With ``mirror_covariances`` (:meth:`OutputWorker.recorder`) the built-in estimators' per-frame
    covariances are computed in the child too (:meth:`mirror_covariance`): the harness sends each
    frame's changes to their consider terms, which cost less to pickle than the covariances cost to
    compute."""

    active = True
    _serials = iter(range(1 << 62))

    def __init__(self, worker: OutputWorker, path, *, mirror_covariances: bool = False, **kwargs) -> None:
        image_every_n, jpeg_quality = kwargs.get("image_every_n", 1), kwargs.get("jpeg_quality", 80)
        if image_every_n < 1:  # Recorder's own checks, here so that they fail at once
            raise ValueError(f"image_every_n must be >= 1, got {image_every_n}")
        if jpeg_quality is not None and not 1 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100 or None, got {jpeg_quality}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._worker = worker
        self._closed = False
        self._image_every_n = int(image_every_n)
        self._images_seen = 0  # the child's Recorder counts the same images (stores_image, log_camera)
        self._orbit_key: tuple | None = None  # the last circle sent (log_orbit)
        self._serial = next(RemoteRecorder._serials)  # (the child's replicas of this recording's estimators)
        self.mirrors_covariances = bool(mirror_covariances)  # (sim.harness.scoring.Scoring asks)
        self._intr_obj: object = None  # the last camera intrinsics sent as numbers, and those numbers
        self._intr_tuple: tuple = ()
        worker.send("open", (str(self.path), kwargs))

    def mirror_covariance(self, name: str, estimator, t_s: float):
        """What to pass as ``name``'s entry of :meth:`log_estimates`' ``covariances`` for ``estimator``: a
        token the child turns into the covariance (an estimator with ``covariance_mirror``, journaling
        since before its first sample: :meth:`sim.harness.scoring.Scoring`), else the covariance."""
        mirror = getattr(estimator, "covariance_mirror", None)
        if mirror is None:
            return estimator.covariance(t_s)
        changes, consider, value = mirror(t_s)
        return _MirroredCovariance((self._serial, name), changes, consider, value)

    def _call(self, name: str, args, kwargs, now: bool = False) -> None:
        if self._closed:
            raise RuntimeError(f"Recorder for {self.path} is closed")
        self._worker.send("call", (name, args, kwargs), now=now)

    def log_static_scene(self, *args, **kwargs) -> None:
        self._call("log_static_scene", args, kwargs)

    def log_scene(self, scene, target_truth_ned_m, home_lat_lon_alt=None) -> None:
        """The scene itself goes to the child (~0.3 MB), which builds its meshes (~0.2 s, off this core)."""
        self._call("log_scene", (scene, target_truth_ned_m, home_lat_lon_alt), {})

    def log_uav(self, t_s, pos_ned_m, R_ned_from_body, airspeed_mps, altitude_m, wind_ned_mps) -> None:
        """Sent as plain numbers (:meth:`OutputWorker.send_flat`) when every argument converts."""
        if self._closed:
            raise RuntimeError(f"Recorder for {self.path} is closed")
        try:
            vals = (float(t_s), *_floats(pos_ned_m, 3), *_floats(R_ned_from_body, 9), float(airspeed_mps), float(altitude_m))
            vals += tuple(_floats(wind_ned_mps, 3))
        except (TypeError, ValueError):  # not numbers of those sizes: the call itself, for the Recorder's own error
            self._call("log_uav", (t_s, pos_ned_m, R_ned_from_body, airspeed_mps, altitude_m, wind_ned_mps), {})
            return
        self._worker.send_flat("log_uav", vals)

    def log_gimbal(self, t_s, commanded_rad, actual_rad) -> None:
        """Sent as plain numbers when every argument converts."""
        if self._closed:
            raise RuntimeError(f"Recorder for {self.path} is closed")
        try:
            vals = (float(t_s), *_floats(commanded_rad, 2), *_floats(actual_rad, 2))
        except (TypeError, ValueError):
            self._call("log_gimbal", (t_s, commanded_rad, actual_rad), {})
            return
        self._worker.send_flat("log_gimbal", vals)

    def log_target_motion(self, *args, **kwargs) -> None:
        self._call("log_target_motion", args, kwargs)

    def log_target(self, *args, **kwargs) -> None:
        self._call("log_target", args, kwargs)

    def stores_image(self, ahead: int = 0) -> bool:
        """:meth:`Recorder.stores_image`, counted here."""
        return (self._images_seen + ahead) % self._image_every_n == 0

    def log_camera(self, t_s, pos_cam_ned_m, R_ned_from_cam_thesis, intrinsics, image_rgb=None, detection_xy=None) -> None:
        """A frame without a stored image goes as plain numbers when every argument converts (the
        intrinsics as :func:`sim.output.recording._intrinsics_tuple` makes them)."""
        now = False
        if image_rgb is not None:
            if not self.stores_image(0):  # the child only counts it: a placeholder, not 0.9 MB through the pipe
                image_rgb = _NOT_STORED
            else:  # in a shared slot where one is free; sent at once, so that the child frees it soon
                image_rgb = self._worker.image_ref(image_rgb)
                now = isinstance(image_rgb, _SlotImage)
            self._images_seen += 1
        if image_rgb is None or image_rgb is _NOT_STORED:
            if self._closed:
                raise RuntimeError(f"Recorder for {self.path} is closed")
            try:
                vals = (float(t_s), *_floats(pos_cam_ned_m, 3), *_floats(R_ned_from_cam_thesis, 9), *self._intrinsics(intrinsics))
                vals += (image_rgb is not None, *(() if detection_xy is None else _floats(detection_xy, 2)))
            except (TypeError, ValueError, AttributeError):  # (intrinsics of another kind: given as they are)
                pass
            else:
                self._worker.send_flat("log_camera", vals)
                return
        self._call("log_camera", (t_s, pos_cam_ned_m, R_ned_from_cam_thesis, intrinsics, image_rgb, detection_xy), {}, now=now)

    def _intrinsics(self, intrinsics) -> tuple:
        """The six numbers the child's Recorder takes from ``intrinsics`` (kept for the same object)."""
        if intrinsics is not self._intr_obj:
            i = intrinsics
            self._intr_tuple = (float(i.fx_px), float(i.fy_px), float(i.ox_px), float(i.oy_px), int(i.width_px), int(i.height_px))
            self._intr_obj = intrinsics  # (after: an object without them keeps the previous one's out)
        return self._intr_tuple

    def log_estimates(self, *args, **kwargs) -> None:
        self._call("log_estimates", args, kwargs)

    def log_orbit(self, t_s, center_ne_m, radius_m, altitude_m, n_points: int = 73) -> None:
        """Sent only when the circle changed: the child's Recorder would drop it (its key is the same)."""
        c = np.asarray(center_ne_m, dtype=float).reshape(2)
        key = (float(c[0]), float(c[1]), float(radius_m), float(altitude_m), int(n_points))
        if key == self._orbit_key:
            return
        self._orbit_key = key
        if self._closed:
            raise RuntimeError(f"Recorder for {self.path} is closed")
        self._worker.send_flat("log_orbit", (float(t_s), *key))

    def log_event(self, *args, **kwargs) -> None:
        self._call("log_event", args, kwargs)

    def flush(self) -> None:
        self._call("flush", (), {})

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self, wait: bool = True) -> None:
        """Finalise the file in the child and wait for it (OutputWorkerError if it failed); idempotent.
        ``wait=False``: the request only, its reply read by the worker's next :meth:`OutputWorker.wait`
        (the parent writes its own outputs meanwhile)."""
        if self._closed:
            return
        self._closed = True
        self._worker.request("close")
        if wait:
            self._worker.wait()

    def __enter__(self) -> RemoteRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------- the child


def _reader(fd: int, q) -> None:
    """Drain ``fd`` into ``q`` in large blocks as they arrive (b"" at the end), so that the parent
    seldom waits on a full pipe while this process imports; one GIL hand-over per block."""
    while True:
        try:
            block = os.read(fd, 1 << 20)
        except OSError:
            block = b""
        q.put(block)
        if not block:
            return


def _frames(q):
    """The decoded frames of the blocks in ``q``; stops at the end of the input."""
    buf = bytearray()
    pos = 0
    while True:
        while len(buf) - pos >= _LEN.size:
            (n,) = _LEN.unpack_from(buf, pos)
            if len(buf) - pos - _LEN.size < n:
                break
            start = pos + _LEN.size
            yield pickle.loads(memoryview(buf)[start : start + n])
            pos = start + n
        block = q.get()
        if not block:
            return
        del buf[:pos]
        pos = 0
        buf += block


def _plot_both(cols, names, out_dir: Path, title: str) -> None:
    """:func:`sim.output.plots.plot_run`, its two figures drawn at once: the second by a forked copy of
    this process (the parent waits for the plots with its core idle; ~0.1 s of the run's end), where
    fork exists. The forked copy draws, writes and exits (``os._exit``: no teardown of rerun)."""
    from sim.output.plots import PLOTS, plot_one, plot_run

    first, second = PLOTS
    if not hasattr(os, "fork") or not len(cols.get("t_s", ())):
        plot_run(cols, names, out_dir, title=title)
        return
    out_dir.mkdir(parents=True, exist_ok=True)
    pid = os.fork()
    if pid == 0:  # the copy
        code = 1
        try:
            plot_one(second, cols, names, out_dir, title)
            code = 0
        except BaseException:  # noqa: BLE001 (the copy's traceback to the worker's stderr; the exit code tells the worker)
            import traceback

            traceback.print_exc()
        finally:
            sys.stderr.flush()
            os._exit(code)
    try:
        plot_one(first, cols, names, out_dir, title)
    finally:
        _, status = os.waitpid(pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"drawing {second} failed (exit status {os.waitstatus_to_exitcode(status)}; the traceback above)")


def _reply(out, ok: bool, text=None) -> None:
    out.write(_frame("ok" if ok else "error", text))
    out.flush()


def main(argv: list[str]) -> int:
    import queue
    import signal
    import threading
    import traceback

    # The module the pickles name (run as __main__, this file is another module object): its globals
    # are the ones the unpickled calls (_slot_image, _mirrored_covariance) use
    from sim.output import output_worker as this

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C, then closes the recording
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    stdout = sys.stdout.buffer
    sys.stdout = sys.stderr  # nothing but replies on the reply pipe
    q: queue.Queue = queue.Queue()
    threading.Thread(target=_reader, args=(sys.stdin.fileno(), q), daemon=True).start()
    for arg in argv[1:]:
        if arg.startswith("--image-slots="):
            fd, capacity = arg.split("=", 1)[1].split(":")
            this._map_slots(int(fd), int(capacity))
    wanted = set((argv[0] if argv else "").split(","))
    if "recording" in wanted:
        import sim.output.recording  # noqa: F401  (rerun, while the parent flies)
    if "plots" in wanted:
        import sim.output.plots  # noqa: F401  (matplotlib)

        sim.output.plots._plt()
    rec = None
    failed: str | None = None  # the first error of the recording: reported at its close
    for op, payload in _frames(q):
        if op == "exit":
            if rec is None or rec.closed:  # every reply sent, every file closed: skip the interpreter's
                sys.stderr.flush()  # teardown (rerun's and matplotlib's, ~0.4 s the parent would wait)
                os._exit(0)
            break
        try:
            if op == "open":
                from sim.output.recording import Recorder

                path, kwargs = payload
                rec, failed = Recorder(path, **kwargs), None
            elif op == "flat":
                if failed is None:
                    name, values = payload
                    this._UNFLAT[name](rec, values)
            elif op == "call":
                if failed is None:
                    name, args, kwargs = payload
                    getattr(rec, name)(*args, **kwargs)
            elif op == "close":
                if rec is not None:
                    rec.close()
                failed = failed or (this._MIRROR_ERRORS[0] if this._MIRROR_ERRORS else None)
                if failed is not None:
                    _reply(stdout, False, f"recording: {failed}")
                else:
                    _reply(stdout, True)
                this._REPLICAS.clear()
                this._MIRROR_ERRORS.clear()
            elif op == "plot":
                cols, names, out_dir, title = payload
                _plot_both(cols, names, Path(out_dir), title)
                _reply(stdout, True)
            else:
                raise ValueError(f"unknown request {op!r}")
        except Exception as exc:  # noqa: BLE001 (reported to the parent)
            text = f"{type(exc).__name__}: {exc}"
            traceback.print_exc()
            if op in ("plot", "close"):
                _reply(stdout, False, f"{op}: {text}")
            elif failed is None:
                failed = text
    if rec is not None and not rec.closed:
        rec.close()  # the parent went away: keep what was recorded
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
