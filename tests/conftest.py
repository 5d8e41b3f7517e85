import os

os.environ.setdefault("MUJOCO_GL", "egl")

from casco_robot.blas import one_blas_thread  # noqa: E402

one_blas_thread()  # as every entry point does: the suite measures what users run (casco_robot.blas)
