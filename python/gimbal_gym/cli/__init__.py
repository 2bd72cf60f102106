"""The ``gimbal-gym`` commands, one module each (``main`` dispatches), and what only the
commands use: the policies named on a command line (``comparison``), the checked settings
(``settings``) and the summary statistics of their metrics (``stats``)."""
