"""The measurements behind ``gimbal-gym bench``: the rows and their timing
(``throughput``) and the numpy baseline plant (``numpy_gimbal``)."""
