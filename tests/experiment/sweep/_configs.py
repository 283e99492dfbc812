"""The sweep tests' configuration files: one template, the scenes' positions, resolution and scan step varied."""

from __future__ import annotations


def sweep_toml(positions: list[str], resolution_m: float, step_rad: float) -> str:
    """A sweep of the yellow arena at ``positions`` (noise seeds 0 and 1, scales 0 and 1, the sonar and the IR,
    Murphy's and the bounded model, the dumb and the Bayes fusion) at ``resolution_m``, scans stepping
    ``step_rad``."""
    listed = ", ".join(f'"{p}"' for p in positions)
    return f"""
[sweep]
arenas = ["yellow"]
positions = [{listed}]
noise_seeds = [0, 1]
noise_scales = [0.0, 1.0]
sensors = ["sonar", "ir"]
sensor_models = ["murphy", "bounded"]
resolutions_m = [{resolution_m}]

[scan]
step_rad = {step_rad}

[[fusion]]
method = "dumb"

[[fusion]]
method = "bayes"
"""
