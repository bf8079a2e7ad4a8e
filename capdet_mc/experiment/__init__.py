"""The paper's air-bearing experiments (Sec. 6), simulated in closed loop: see :mod:`capdet_mc.experiment.run`."""
