"""The diffusion core: noise schedules and samplers (:mod:`.schedulers`), flow matching's
paths and integrators (:mod:`.flow`), the min-max normaliser (:mod:`.normalize`) and the EMA of
weights (:mod:`.ema`).

Owns: the mathematics that the course teaches in notebooks 01 and 08, on plain tensors, with no simulator.
May import: nothing of dp_lab.
"""
