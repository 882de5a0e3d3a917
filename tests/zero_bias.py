"""A model whose bias forces are identically zero, with an analytic twin: a cart on a slide
along x under gravity along −z (gravity is across the slide, and one slide has no velocity
coupling). For the one rule of a quantity that is zero on both sides
(``el_harness.validate.checks.zero_quantity_control``), on the twin and the Pinocchio paths."""

from __future__ import annotations

import dataclasses
import types
from pathlib import Path

import mujoco
import numpy as np

from el_harness.sim.plant import Plant

XML = """
<mujoco model="xslider">
  <option timestep="1e-3" gravity="0 0 -9.81"><flag contact="disable"/></option>
  <worldbody>
    <body name="cart">
      <joint name="x" type="slide" axis="1 0 0" damping="0.4"/>
      <geom type="box" size="0.1 0.05 0.05" contype="0" conaffinity="0"/>
      <inertial pos="0 0 0" mass="1.3" diaginertia="1e-3 1e-3 1e-3"/>
    </body>
  </worldbody>
  <actuator><motor name="f" joint="x" gear="1"/></actuator>
</mujoco>
"""
AXIS_Z = 0.0
"""The slide's axis along z: gravity's share of the slide."""


@dataclasses.dataclass(frozen=True)
class Params:
    m: float = 1.3
    b: float = 0.4
    g: float = 9.81
    spurious: float = 0.0
    """A constant bias force the engine does not have (the negative control's wrong twin)."""

    def replace(self, **changes) -> "Params":
        return dataclasses.replace(self, **changes)


def terms(q, qvel, params: Params):
    q, qvel = np.atleast_2d(q), np.atleast_2d(qvel)
    n = q.shape[0]
    g = np.full((n, 1), params.g * params.m * AXIS_Z + params.spurious)
    return np.full((n, 1, 1), params.m), np.zeros((n, 1)), g, -params.b * qvel


TWIN = types.SimpleNamespace(
    __name__="xslider", NAME="xslider", terms=terms,
    M=lambda q, params: terms(q, np.zeros_like(np.atleast_2d(q)), params)[0],
    C=lambda q, qvel, params: np.zeros((np.atleast_2d(q).shape[0], 1, 1)),
    # g is the twin's gravity parameter, but it cannot move a bias across the slide
    NEGATIVE_CONTROL_PARAM={"mass_matrix": "m", "bias": "g", "passive": "b", "inverse_dynamics": "m"})


def write(folder: Path) -> Path:
    path = folder / "xslider.xml"
    path.write_text(XML)
    return path


def plant(folder: Path, spurious: float = 0.0) -> Plant:
    path = write(folder)
    return Plant(name="xslider", module=TWIN, model=mujoco.MjModel.from_xml_path(str(path)),
                 params=Params(spurious=spurious), xml=XML, source=str(path))
