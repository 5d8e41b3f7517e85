"""franky-sim on loopback: a subprocess serving one simulated FR3 over libfranka's protocol (tests, bench).

    python -m execution.franky_sim [--slowdown 1.0] [--wrist-damping 100] [--max-seconds 600]

franky-sim (``pip install franky-sim``, in the test extra) steps a MuJoCo FR3 once per 1 ms robot
cycle and answers on a free 127.x.y.z address (port 1337, the FCI's); :class:`FrankySim` starts it
and reads that address. ``--slowdown`` k makes every robot cycle take at least k ms of wall time
(robot time is what the client sees, so k > 1 gives a loaded machine's client more time per
cycle). The server exits by itself after ``--max-seconds`` or when the process that started it is
gone, so a crashed test leaves nothing running.

Its world holds only the arm: no objects, no contacts, no external force estimate (all zero), no
reflexes or errors (error recovery always succeeds), ``control_command_success_rate`` fixed at 1.

``--user-stop-after S [--user-stop-hold H]``: the operator presses the user stop S s (robot time)
into the first motion and releases it H s later (never without ``--user-stop-hold``), as the
robot answers it: the running motion ends with libfranka's ``kEmergencyAborted``, the state
reports ``kUserStopped``, and while it is pressed every motion is refused and error recovery
ends ``kEmergencyAborted`` (:class:`UserStop`).

``--wrist-damping``: franky-sim's joint controller is a PD with gravity and Coriolis compensation
applied as an explicit torque; its default damping of joints 5-7 (200 Nms/rad at the 1 ms step,
armature 0.074) makes joint 7 chatter at rest (±0.08 rad/s alternating every cycle), which the
server reports as a 4 rad/s² desired acceleration and franky starts its Ruckig from. 100 Nms/rad
(the default here) is quiet; ``--wrist-damping 200`` restores franky-sim's own value.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import queue
import subprocess
import sys
import threading
import time
from types import TracebackType
from typing import Any

WRIST_DAMPING = 100.0  # Nms/rad on joints 5-7 (franky-sim's default: 200)


def available() -> bool:
    """franky and franky-sim are both importable."""
    return importlib.util.find_spec("franky") is not None and importlib.util.find_spec("franky_sim") is not None


class FrankySim:
    """A franky-sim server in a subprocess; ``address`` once started. Use as a context manager."""

    def __init__(
        self,
        slowdown: float = 1.0,
        wrist_damping: float | None = WRIST_DAMPING,
        max_seconds: float = 600.0,
        start_timeout: float = 60.0,
        user_stop_after: float | None = None,
        user_stop_hold: float | None = None,
    ):
        self.slowdown = slowdown
        self.user_stop_after = user_stop_after
        self.user_stop_hold = user_stop_hold
        self.wrist_damping = wrist_damping
        self.max_seconds = max_seconds
        self.start_timeout = start_timeout
        self.address: str | None = None
        self.process: subprocess.Popen[str] | None = None

    def start(self) -> str:
        cmd = [sys.executable, "-m", "execution.franky_sim", "--slowdown", str(self.slowdown)]
        cmd += ["--max-seconds", str(self.max_seconds)]
        if self.wrist_damping is not None:
            cmd += ["--wrist-damping", str(self.wrist_damping)]
        if self.user_stop_after is not None:
            cmd += ["--user-stop-after", str(self.user_stop_after)]
        if self.user_stop_hold is not None:
            cmd += ["--user-stop-hold", str(self.user_stop_hold)]
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]))
        self.process = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, stdin=subprocess.DEVNULL
        )
        lines: queue.Queue[str] = queue.Queue()
        out = self.process.stdout
        assert out is not None

        def pump() -> None:
            for line in out:
                lines.put(line)

        threading.Thread(target=pump, daemon=True).start()
        seen: list[str] = []
        deadline = time.monotonic() + self.start_timeout
        while time.monotonic() < deadline:
            try:
                line = lines.get(timeout=0.1)
            except queue.Empty:
                if self.process.poll() is not None:
                    break
                continue
            seen.append(line.rstrip())
            if line.startswith("ADDRESS "):
                self.address = line.split()[1]
                return self.address
        self.close()
        raise RuntimeError(f"franky-sim did not start within {self.start_timeout:g} s: {' | '.join(seen[-5:])}")

    def close(self) -> None:
        p, self.process = self.process, None
        if p is None or p.poll() is not None:
            return
        p.terminate()
        try:
            p.wait(5.0)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5.0)

    def __enter__(self) -> FrankySim:
        self.start()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


class UserStop:
    """The operator's user stop on a franky-sim robot server (``rs``), driven by its 1 ms cycles: pressed
    ``after`` s of motion (robot time) into the first motion, released ``hold`` s later (None: never).
    Pressed: the running motion is answered ``kEmergencyAborted`` and the arm holds where it is, the
    state reports ``kUserStopped``, a new motion is refused (``kCommandRejectedDueToActivatedSafety-
    Functions``) and error recovery ends ``kEmergencyAborted``: libfranka's answers to a real one."""

    def __init__(self, rs: Any, after: float, hold: float | None) -> None:
        from franky_sim import franka_robot_protocol as p

        self.rs, self.after, self.hold = rs, after, hold
        self.pressed, self.released = False, False
        self.moving_s = self.held_s = 0.0
        stop = self
        base: Any = type(rs)

        class Served(base):
            @property
            def robot_state(self) -> Any:
                s = base.robot_state.fget(self)
                return s.replace(robot_mode=p.RobotMode.kUserStopped) if stop.pressed else s

        rs.__class__ = Served
        move, recovery = p.MoveCommand.handle, p.AutomaticErrorRecoveryCommand.handle

        def handle_move(cmd: Any, server: Any) -> None:
            if stop.pressed:
                cmd.reply(p.MoveStatus.kCommandRejectedDueToActivatedSafetyFunctions)
            else:
                move(cmd, server)

        def handle_recovery(cmd: Any, server: Any) -> None:
            if stop.pressed:
                cmd.reply(p.AutomaticErrorRecoveryStatus.kEmergencyAborted)
            else:
                recovery(cmd, server)

        p.MoveCommand.handle = handle_move
        p.AutomaticErrorRecoveryCommand.handle = handle_recovery
        self.protocol = p

    def tick(self) -> None:
        """One robot cycle."""
        p, rs = self.protocol, self.rs
        if self.pressed:
            self.held_s += 1e-3
            if self.hold is not None and self.held_s >= self.hold:
                self.pressed, self.released = False, True
            return
        if self.released or rs.current_motion_id == 0:
            return
        self.moving_s += 1e-3
        if self.moving_s >= self.after:
            p.BaseCommand.send_response(
                rs._tcp_socket, p.RobotCommand.kMove, rs.current_motion_id, p.MoveStatus.kEmergencyAborted
            )
            rs.stop_motion(send_preemption_signal=False)
            rs.reset_current_motion_id()
            self.pressed = True


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--slowdown", type=float, default=1.0, help="wall ms per 1 ms robot cycle, at least (default 1)")
    ap.add_argument("--wrist-damping", type=float, default=WRIST_DAMPING, help="Nms/rad on joints 5-7")
    ap.add_argument("--max-seconds", type=float, default=600.0, help="exit after this long (s)")
    ap.add_argument("--user-stop-after", type=float, help="press the user stop this long into the first motion (s)")
    ap.add_argument("--user-stop-hold", type=float, help="release it this long after (s; default: never)")
    args = ap.parse_args(argv)
    import franky_sim
    from franky_sim.mujoco_simulator import MUJOCO_DEFAULT_KV, MujocoSimulator

    kv = tuple(MUJOCO_DEFAULT_KV[:4]) + (float(args.wrist_damping),) * 3
    parent, deadline = os.getppid(), time.monotonic() + args.max_seconds
    with MujocoSimulator(enable_visualization=False) as sim:
        robot = sim.add_robot(kv=kv)
        with franky_sim.SimulationServer(sim) as server:
            stop = None
            if args.user_stop_after is not None:
                stop = UserStop(server.robot_servers[0], args.user_stop_after, args.user_stop_hold)
            print(f"ADDRESS {robot.hostname} joint damping {kv}", flush=True)
            k = 0
            while True:
                server.run_once(args.slowdown)
                if stop is not None:
                    stop.tick()
                k += 1
                if k % 500 == 0 and (os.getppid() != parent or time.monotonic() > deadline):
                    return 0


if __name__ == "__main__":
    sys.exit(main())
