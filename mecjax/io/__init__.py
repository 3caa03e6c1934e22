"""Importing real logs: ROS 2 bags and CSV files, by a mapping file, to a recording.

* :mod:`mecjax.io.mapping`: the mapping file (TOML or YAML) and its checks;
* :mod:`mecjax.io.units`: units and their factors to SI;
* :mod:`mecjax.io.bag`: reading topics from a bag with ``rosbags``;
* :mod:`mecjax.io.table`: reading columns from a CSV file;
* :mod:`mecjax.io.timebase`: one time base for fields sampled at different times;
* :mod:`mecjax.io.log`: :func:`import_log`, all of it together.

Example::

    from mecjax.io import import_log
    rec, report = import_log("run_2026_12_16/", "robot.toml")
"""

from .log import import_log, read_recording

__all__ = ["import_log", "read_recording"]
