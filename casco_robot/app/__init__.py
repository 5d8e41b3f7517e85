"""The app: the ``casco-robot`` command line (:mod:`casco_robot.app.cli`), the pipeline perceive ->
assess -> plan -> execute (:mod:`casco_robot.app.pipeline`) and its TOML configuration
(:mod:`casco_robot.app.config`). It stands on every other package; nothing below imports it.
"""
