"""What ``--seed N`` means for a walking run: ``N = 0`` is the nominal run (as it always was);
``N > 0`` draws from N a launch perturbation and sensor noise, so "over 5 seeds" means 5
different runs of the same plant and command.

* **Launch perturbation**: the pelvis starts with a horizontal velocity, each component
  uniform in ``+-LAUNCH_VELOCITY`` m/s (the robot settles from it before it walks).
* **Sensor noise**: white noise on the measured q and v with standard deviations drawn as a
  randomized plant draws its own (``robots.RandomizationRanges.q_noise`` / ``v_noise``: uniform
  between 0 and the range's bound), from the seed's own stream. A plant that already has
  sensor noise keeps its levels; the seed gives it a different noise stream.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: m/s: bound of each horizontal component of the pelvis velocity at the start of a seeded run
LAUNCH_VELOCITY = 0.1
#: largest seed accepted (numpy's SeedSequence takes any; 2^32 keeps them portable)
MAX_SEED = 2**32 - 1


@dataclass(frozen=True)
class RunSeed:
    """The perturbations of one seeded run.

    Attributes:
        seed: the ``--seed`` value (> 0).
        launch_velocity: (2,) initial pelvis velocity (x, y, world), m/s.
        q_noise, v_noise: sensor-noise standard deviations (rad or m; rad/s or m/s).
    """

    seed: int
    launch_velocity: tuple[float, float]
    q_noise: float
    v_noise: float

    def to_dict(self) -> dict:
        return {"seed": self.seed, "launch_velocity_m_per_s": list(self.launch_velocity),
                "sensor_noise": {"q_std": self.q_noise, "v_std": self.v_noise}}


def draw(seed: int, q_noise_bound: float | None = None, v_noise_bound: float | None = None) -> RunSeed | None:
    """The perturbations of ``--seed seed`` (None for 0: the nominal run). The noise bounds
    default to the moderate randomization ranges (``robots.RandomizationRanges``)."""
    if not 0 <= seed <= MAX_SEED:
        raise ValueError(f"--seed must be in [0, {MAX_SEED}], got {seed}")
    if seed == 0:
        return None
    if q_noise_bound is None or v_noise_bound is None:
        from robots import RandomizationRanges

        ranges = RandomizationRanges()
        q_noise_bound = ranges.q_noise if q_noise_bound is None else q_noise_bound
        v_noise_bound = ranges.v_noise if v_noise_bound is None else v_noise_bound
    rng = np.random.default_rng([seed, 2718])
    v = rng.uniform(-LAUNCH_VELOCITY, LAUNCH_VELOCITY, 2)
    return RunSeed(seed, (float(v[0]), float(v[1])), float(rng.uniform(0.0, q_noise_bound)),
                   float(rng.uniform(0.0, v_noise_bound)))


def reset(backend, q0: np.ndarray, run_seed: RunSeed | None) -> None:
    """Reset ``backend`` to ``q0`` (nq,), at rest for the nominal run; for a seeded run with
    its launch velocity and its sensor noise (a plant with noise of its own keeps its levels)."""
    if run_seed is None:
        backend.reset(q0)
        return
    from robots.spatial import quat_to_matrix

    v0 = np.zeros(backend.nv)  # Pinocchio's free-flyer velocity is in the base frame
    v0[:3] = quat_to_matrix(q0[3:7]).T @ np.array([*run_seed.launch_velocity, 0.0])
    plant = getattr(backend, "plant", None)
    q_std = run_seed.q_noise if plant is None or not plant.q_noise else float(plant.q_noise)
    v_std = run_seed.v_noise if plant is None or not plant.v_noise else float(plant.v_noise)
    backend.set_sensor_noise(q_std, v_std, run_seed.seed)
    backend.reset(q0, v0)

