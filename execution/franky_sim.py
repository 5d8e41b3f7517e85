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
    ):
        self.slowdown = slowdown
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--slowdown", type=float, default=1.0, help="wall ms per 1 ms robot cycle, at least (default 1)")
    ap.add_argument("--wrist-damping", type=float, default=WRIST_DAMPING, help="Nms/rad on joints 5-7")
    ap.add_argument("--max-seconds", type=float, default=600.0, help="exit after this long (s)")
    args = ap.parse_args(argv)
    import franky_sim
    from franky_sim.mujoco_simulator import MUJOCO_DEFAULT_KV, MujocoSimulator

    kv = tuple(MUJOCO_DEFAULT_KV[:4]) + (float(args.wrist_damping),) * 3
    parent, deadline = os.getppid(), time.monotonic() + args.max_seconds
    with MujocoSimulator(enable_visualization=False) as sim:
        robot = sim.add_robot(kv=kv)
        with franky_sim.SimulationServer(sim) as server:
            print(f"ADDRESS {robot.hostname} joint damping {kv}", flush=True)
            k = 0
            while True:
                server.run_once(args.slowdown)
                k += 1
                if k % 500 == 0 and (os.getppid() != parent or time.monotonic() > deadline):
                    return 0


if __name__ == "__main__":
    sys.exit(main())
