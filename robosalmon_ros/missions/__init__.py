"""Graph runs: a mission on the node graph from start-up to its collected run.

Below the commands (which parse and dispatch) and above the nodes (the lock-step run composes
them in its own process for ``--single-process``):

* :mod:`.session`: what every run shares: its ROS environment, context and executor, the
  supervisor of its node processes, its phases' wall times, and the teardown in one order;
* :mod:`.paths`: the one rule for guidance's answers to a mission's own path;
* :mod:`.lockstep`: the simulated graph in lock-step (``robosalmon mission``);
* :mod:`.realtime`: the wall-clock graph, with the servo in the loop or not (``mission --hil``,
  ``mission --realtime``, the shore's half of ``--remote-vehicle``);
* :mod:`.world`: several fish under one world clock (a mission file's ``vehicles:``);
* :mod:`.vehicle`: the vehicle's half, on the vehicle computer (``robosalmon vehicle``);
* :mod:`.outcome`: how a run ended, for all of them.
"""
