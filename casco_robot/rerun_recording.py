"""The Rerun recording under the log: where it goes (:class:`RerunTarget`: a saved file, a spawned or a
remote viewer, or off; a viewer address checked before any work) and the stream's life. A saved
recording is written to a temporary file renamed into place on close, so an interrupted run keeps
the previous file; its writer is asked whether it still writes (a full disk is an OutputError at
once, not minutes later); a viewer that cannot be had is a :class:`RerunWarning` and the run goes
on. What is logged, and where, is :mod:`casco_robot.rerun_log`'s (``RerunLog`` is this class's
only subclass).
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Self

if TYPE_CHECKING:
    import rerun

# A saved recording's writer thread is asked at most this often (wall s) whether it still writes:
# a full disk stops it early, and the run must not go on for minutes to an error at the end.
SINK_CHECK_S = 1.0
# How long a viewer gets to take what is left when the log is closed, and to accept a connection.
VIEWER_FLUSH_S = 5.0
VIEWER_CONNECT_S = 2.0
VIEWER_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")
# Bytes a saved recording needs free to be sent its blueprint (about 35 kB) without a risk of the disk
# filling while it is written (see RerunRecording._room_for_layout).
LAYOUT_ROOM = 1_000_000


@dataclass
class RerunTarget:
    """Where the log goes: ``save`` to a .rrd file, ``spawn`` a viewer, ``connect`` to a remote viewer, or ``off``."""

    mode: str = "off"
    path: str | None = None  # file for save, address for connect

    @staticmethod
    def parse(spec: str | None) -> RerunTarget:
        """``"save FILE"``, ``"spawn"``, ``"connect ADDR"``, ``"off"`` or None."""
        if not spec or spec == "off":
            return RerunTarget("off")
        parts = spec.split(maxsplit=1)
        if parts[0] == "spawn":
            return RerunTarget("spawn")
        if parts[0] == "connect" and len(parts) == 2:
            return RerunTarget("connect", viewer_url(parts[1]))
        if parts[0] == "save" and len(parts) == 2:
            return RerunTarget(parts[0], parts[1])
        from casco_robot.errors import ConfigError

        raise ConfigError(f"rerun target {spec!r} not understood; use 'spawn', 'save FILE', 'connect ADDR' or 'off'")


class RerunWarning(UserWarning):
    """Rerun logging could not start or ended early (no viewer, viewer unreachable); the run goes on."""


def viewer_url(address: str) -> str:
    """The gRPC URL of a Rerun viewer: ``HOST:PORT`` or ``rerun+http://HOST:PORT/proxy`` (``/relay``, and the
    ``rerun://`` and ``rerun+https://`` schemes, too); ConfigError for anything else, before any work."""
    import re
    from urllib.parse import urlsplit

    from casco_robot.errors import ConfigError

    a = address.strip()
    bare = "://" not in a
    if bare:
        a = f"rerun+http://{a}/proxy"
    u = urlsplit(a)
    try:
        port = u.port
    except ValueError:
        port = -1
    if bare and not re.fullmatch(r"([^\s:/\[\]]+|\[[0-9A-Fa-f:.]+\]):\d+", address.strip()):
        port = -1  # a bare address needs its port: HOST:PORT
    if not a.startswith(VIEWER_SCHEMES) or not u.hostname or u.path not in ("/proxy", "/relay") or port == -1:
        raise ConfigError(
            f"--rerun connect {address!r}: not a Rerun viewer address; use HOST:PORT or "
            "rerun+http://HOST:PORT/proxy (the address `rerun` prints when it starts)"
        )
    return a


def _viewer_unreachable(url: str) -> str | None:
    """Why nothing accepts a connection at the viewer ``url`` (within VIEWER_CONNECT_S), or None."""
    import socket
    from urllib.parse import urlsplit

    u = urlsplit(url)
    port = u.port or (443 if url.startswith("rerun+https://") else 9876)
    try:
        socket.create_connection((u.hostname, port), timeout=VIEWER_CONNECT_S).close()
    except OSError as e:
        return f"{e.strerror or type(e).__name__}" if not isinstance(e, TimeoutError) else "no answer"
    return None


def _import_rerun() -> Any:
    """The rerun module, imported with its Rust log quiet unless RUST_LOG says otherwise: its multi-line
    ERROR reports of a failing sink or viewer would follow the one-line message this module gives."""
    if "rerun" not in sys.modules and "RUST_LOG" not in os.environ:
        os.environ["RUST_LOG"] = "off"
        try:
            import rerun
        finally:
            os.environ.pop("RUST_LOG", None)
    import rerun

    return rerun


def _first_line(e: BaseException) -> str:
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    return lines[0] if lines else type(e).__name__


class RerunRecording:
    """A recording stream on a target, opened, watched and closed (the base of ``RerunLog``)."""

    def __init__(self, target: RerunTarget | None = None, application_id: str = "casco-robot") -> None:
        self.target = target or RerunTarget("off")
        self.enabled = self.target.mode != "off"
        self.rec: rerun.RecordingStream | None = None
        self._tmp: Path | None = None
        self._checked = 0.0
        self._failure: Exception | None = None  # a saved recording that failed: close() raises it again
        if not self.enabled:
            return
        rr = _import_rerun()

        self.rr = rr
        self.rec = rr.RecordingStream(application_id)
        if self.target.mode == "save":
            from casco_robot.jsondoc import reserve_temp

            # streamed into a temporary file renamed into place on close(): an interrupted run
            # keeps the previous recording instead of a truncated one
            self._tmp = reserve_temp(self._target_path())
            try:
                self.rec.save(str(self._tmp))
            except RuntimeError as e:  # the file sink could not even write its header
                self._fail_sink(e)
        elif self.target.mode == "spawn":
            try:
                self.rec.spawn()
            except RuntimeError as e:
                self._without_viewer(
                    f"--rerun spawn: no Rerun viewer could be started ({_first_line(e)}); "
                    "install one with `pip install rerun-sdk`, or use --rerun save FILE"
                )
                return
        elif self.target.mode == "connect":
            why = _viewer_unreachable(self._target_path())
            if why is not None:
                self._without_viewer(
                    f"--rerun connect: no Rerun viewer at {self.target.path} ({why}); start `rerun` there first"
                )
                return
            self.rec.connect_grpc(self._target_path())
        self.rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._check_sink(force=True)
        if self._room_for_layout():  # a saved recording's only once its writer is known to write
            self.rec.send_blueprint(self._layout(rr), make_active=True, make_default=True)
            self._check_sink(force=True)

    def _layout(self, rr: Any) -> Any:
        """The blueprint the recording opens to: the subclass's, which knows the entity paths."""
        raise NotImplementedError

    def _room_for_layout(self) -> bool:
        """Whether the saved recording has LAYOUT_ROOM bytes to take its blueprint: rerun-sdk's flush and
        disconnect wait forever when its file writer dies with a blueprint in flight (a full disk), while
        a writer that dies on ordinary data is reported at once. Without that room the run's next writes
        fail and are reported as usual, so the blueprint is not missed."""
        import shutil

        if self._tmp is None:
            return True
        try:
            room = shutil.disk_usage(self._tmp.parent).free
            import resource  # POSIX: a file-size limit stands for a full disk too

            limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
            if limit != resource.RLIM_INFINITY:
                room = min(room, limit - self._tmp.stat().st_size)
        except ImportError:
            pass
        except OSError:
            return False
        return room >= LAYOUT_ROOM

    def _drop_recording(self) -> None:
        """Stop logging: disconnect the recording (a failing one may refuse) and disable the log."""
        rec, self.rec, self.enabled = self.rec, None, False
        if rec is not None:
            try:
                rec.disconnect()
            except RuntimeError:
                pass

    def _without_viewer(self, why: str) -> None:
        """Warn (one line) and log nothing: a missing viewer does not stop a run."""
        import warnings

        self._drop_recording()
        warnings.warn(f"{why}; the run goes on without Rerun logging", RerunWarning, stacklevel=3)

    def _fail_sink(self, e: BaseException) -> None:
        """The saved recording's writer failed (a full disk): drop the temporary, raise OutputError naming the file."""
        import shutil

        from casco_robot.errors import OutputError

        self._drop_recording()
        tmp, self._tmp = self._tmp, None
        folder = Path(self._target_path()).resolve().parent
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        try:
            left = shutil.disk_usage(folder).free
            free = f"; the disk is full: {left / 1e6:.1f} MB free in {folder}" if left < 100e6 else ""
        except OSError:
            free = ""
        self._failure = OutputError(
            f"cannot write {self.target.path}: the Rerun recording stopped being written ({_first_line(e)}){free}"
        )
        raise self._failure from None

    def _check_sink(self, force: bool = False) -> None:
        """For a saved recording: OutputError as soon as its writer has failed (asked at most every SINK_CHECK_S)."""
        if self._tmp is None or self.rec is None:
            return
        now = time.monotonic()
        if not force and now - self._checked < SINK_CHECK_S:
            return
        self._checked = now
        try:
            self.rec.flush(timeout_sec=60.0)
        except RuntimeError as e:
            self._fail_sink(e)

    def _target_path(self) -> str:
        """The file (save) or address (connect) of the target; ``RerunTarget.parse`` always gives one."""
        if self.target.path is None:
            from casco_robot.errors import ConfigError

            raise ConfigError(f"rerun target {self.target.mode!r} needs a file or an address")
        return self.target.path

    @property
    def _stream(self) -> rerun.RecordingStream:
        """The open recording stream (``enabled`` is only true while there is one)."""
        if self.rec is None:
            raise RuntimeError("the Rerun recording stream is closed")
        return self.rec

    def close(self) -> None:
        """Flush and end the stream; a saved recording replaces the file at its path only now. A saved
        recording whose writer failed raises that OutputError (again, if something swallowed it)."""
        if self._failure is not None:
            raise self._failure
        if self.rec is not None:
            try:
                self.rec.flush(timeout_sec=1e9 if self._tmp is not None else VIEWER_FLUSH_S)
            except RuntimeError as e:
                if self._tmp is not None:
                    self._fail_sink(e)
                import warnings

                warnings.warn(
                    f"the Rerun viewer did not take the whole log ({_first_line(e)})", RerunWarning, stacklevel=2
                )
            self.rec.disconnect()
            self.rec = None
            self.enabled = False
            if self._tmp is not None:
                from casco_robot.jsondoc import commit_temp

                tmp, self._tmp = self._tmp, None
                commit_temp(tmp, self._target_path())

    def abort(self) -> None:
        """End the stream and drop a partial saved recording (the previous file stays)."""
        if self.rec is not None:
            try:
                self.rec.disconnect()
            finally:
                self.rec = None
                self.enabled = False
                if self._tmp is not None:
                    self._tmp.unlink(missing_ok=True)
                    self._tmp = None

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
