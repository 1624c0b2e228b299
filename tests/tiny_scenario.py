"""The tiny scenario of the application tests (CLI, Monte Carlo, report), as TOML text: 3 s of
the sculling-lever-arm motion at 200 Hz, 2 s aided at 5 Hz, then 1 s free-inertial."""

_AIDING = {"gnss_position": "sigma_m = 0.05", "gnss_velocity": "sigma_m_per_s = 0.01"}


def tiny_scenario(
    name: str, seed: int, estimators: tuple[str, ...] = ("ekf",), aiding: tuple[str, ...] = ("gnss_position",)
) -> str:
    """The scenario file text; ``aiding`` kinds from ``gnss_position``, ``gnss_velocity``."""
    est = ", ".join(f'"{e}"' for e in estimators)
    aid = "".join(f'[[calibration.aiding]]\nkind = "{k}"\nrate_hz = 5.0\n{_AIDING[k]}\n' for k in aiding)
    return (
        f'name = "{name}"\ndescription = "3 s of sculling: 2 s aided, 1 s free"\n'
        f'trajectory = "sculling-lever-arm"\nseed = {seed}\nestimators = [{est}]\n'
        '[sensors]\npreset = "navigation-grade"\nnav_rate_hz = 200.0\n'
        f"[calibration]\nduration_s = 2.0\n{aid}[free_inertial]\nduration_s = 1.0\n"
    )
