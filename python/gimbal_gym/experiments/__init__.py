"""The application layer: the experiments behind the ``gimbal-gym`` commands, their
configs and their results code (train, evaluate, sweep, reproduce, the benchmark, the PPC
feasibility map), which the command line (:mod:`gimbal_gym.cli`) and the examples both
call. Nothing here imports :mod:`gimbal_gym.cli`."""
