"""What the two model modules share: compiling MJCF, and checks that a model fits its twin.

A model is a pair of files with one name: ``<name>.xml`` (MJCF, the single source of the
physical parameters) and ``<name>.py`` (the analytic M, C, G and passive forces). The analytic
module reads its parameters back from the *compiled* model by element name
(``params_from_model``), so a variant built with PyMJCF, or a user's own MJCF, carries its
analytic twin with it and the two cannot drift apart.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np

from el_harness.errors import ModelError
from el_harness.inputs import one_line, real, real_array

# dm_control imports a GL backend at import time; the harness never renders.
os.environ.setdefault("MUJOCO_GL", "disable")
from dm_control import mjcf  # noqa: E402

MODELS_DIR = Path(__file__).resolve().parent


def load_root(path: str | os.PathLike) -> mjcf.RootElement:
    """Parses an MJCF file into a PyMJCF tree (for building variants)."""
    try:
        return mjcf.from_path(str(path))
    except Exception as exc:  # PyMJCF raises many types; all mean "not a usable MJCF".
        raise ModelError(f"cannot parse MJCF {path}: {one_line(exc)}") from None


def compile_root(root: mjcf.RootElement) -> mujoco.MjModel:
    """Compiles a PyMJCF tree into an MjModel (assets included)."""
    return compile_text(root.to_xml_string(), root.get_assets())


def compile_text(xml: str, assets: dict | None = None) -> mujoco.MjModel:
    """Compiles MJCF text with its assets (``RootElement.get_assets()``) into an MjModel."""
    try:
        return mujoco.MjModel.from_xml_string(xml, assets)
    except Exception as exc:
        raise ModelError(f"MJCF does not compile: {one_line(exc)}") from None


def compile_path(path: str | os.PathLike) -> mujoco.MjModel:
    """Compiles an MJCF file; MuJoCo's message (with the line) becomes a ModelError."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"MJCF file not found: {path}")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except Exception as exc:
        raise ModelError(f"MJCF {path} does not compile: {one_line(exc)}") from None


def mjcf_xml(model_or_root) -> str:
    """The MJCF text of a PyMJCF tree, or the saved XML of a compiled model."""
    if isinstance(model_or_root, mjcf.RootElement):
        return model_or_root.to_xml_string()
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "model.xml"
        mujoco.mj_saveLastXML(str(out), model_or_root)
        return out.read_text()


def check_common(model: mujoco.MjModel, name: str, joints: tuple[tuple[str, int], ...],
                 actuated: tuple[str, ...]) -> dict[str, int]:
    """Checks what the harness relies on in any model; returns joint name -> dof index.

    MuJoCo compiles models that the harness cannot use (timestep <= 0, NaN armature,
    infinite gravity, negative damping); these are rejected here, by name.

    Args:
      model: compiled model.
      name: analytic model name, for messages.
      joints: expected (joint name, mjtJoint type) pairs, in qpos order.
      actuated: joint names that each carry exactly one actuator, in ctrl order.

    Raises:
      ModelError: naming the first problem found.
    """
    ts = model.opt.timestep
    if not np.isfinite(ts) or ts <= 0:
        raise ModelError(f"{name}: option timestep must be a positive finite number, got {ts!r}")
    if model.njnt != len(joints) or model.nq != len(joints) or model.nv != len(joints):
        got = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(model.njnt)]
        want = [j for j, _ in joints]
        raise ModelError(f"{name}: expected joints {want}, got {got}")
    dof = {}
    type_names = {0: "free", 1: "ball", 2: "slide", 3: "hinge"}
    for i, (jname, jtype) in enumerate(joints):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, jname)
        if jid < 0:
            got = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, k) for k in range(model.njnt)]
            raise ModelError(f"{name}: no joint named {jname!r} (joints: {got})")
        if model.jnt_type[jid] != jtype:
            raise ModelError(f"{name}: joint {jname!r} must be a {type_names[jtype]} joint, "
                             f"got {type_names[int(model.jnt_type[jid])]}")
        if model.jnt_qposadr[jid] != i:
            raise ModelError(f"{name}: joint {jname!r} must be qpos[{i}]")
        dof[jname] = int(model.jnt_dofadr[jid])
    for field in ("body_mass", "body_inertia", "body_ipos", "dof_damping", "dof_armature",
                  "dof_frictionloss", "jnt_stiffness", "qpos_spring", "qpos0",
                  "actuator_gear", "actuator_gainprm", "actuator_biasprm"):
        arr = getattr(model, field)
        if not np.all(np.isfinite(arr)):
            raise ModelError(f"{name}: model field {field} holds non-finite values")
    if not np.all(np.isfinite(model.opt.gravity)):
        raise ModelError(f"{name}: gravity must be finite, got {model.opt.gravity.tolist()}")
    for field in ("body_mass", "dof_damping", "dof_armature", "jnt_stiffness", "dof_frictionloss"):
        arr = getattr(model, field)
        if np.any(arr < 0):
            raise ModelError(f"{name}: model field {field} must be >= 0, got {arr.tolist()}")
    if np.any(model.qpos0 != 0):
        raise ModelError(f"{name}: joint reference positions (qpos0) must be 0, got {model.qpos0.tolist()}")
    if model.nu != len(actuated):
        raise ModelError(f"{name}: expected {len(actuated)} actuator(s) on {list(actuated)}, got {model.nu}")
    # The runner applies u through ctrl and assumes qfrc_actuator = u; the dynamics cross-check
    # never actuates, so force clamps and disabled actuation must be rejected here.
    if model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_ACTUATION or model.opt.disableactuator:
        raise ModelError(f"{name}: actuation must not be disabled (<flag actuation> / disableactuator)")
    if np.any(model.actuator_forcelimited) or np.any(model.jnt_actfrclimited):
        raise ModelError(f"{name}: actuator forces must not be limited (forcerange / actuatorfrcrange); "
                         f"actuator limits belong in the scenario (disturbance.u_max)")
    for a, jname in enumerate(actuated):
        aname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) or f"#{a}"
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, jname)
        is_motor = (model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
                    and model.actuator_trnid[a, 0] == jid
                    and model.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_NONE
                    and model.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
                    and model.actuator_gainprm[a, 0] == 1.0
                    and model.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE
                    and model.actuator_gear[a, 0] == 1.0
                    and not model.actuator_ctrllimited[a])
        if not is_motor:
            raise ModelError(f"{name}: actuator {aname!r} must be an unlimited motor with gear 1 "
                             f"on joint {jname!r} (actuator limits belong in the scenario)")
    return dof


def joint_body_sets(model: mujoco.MjModel, joint_names: tuple[str, ...]) -> list[list[int]]:
    """Partitions the moving bodies by the innermost of the given joints that moves them.

    Returns, for joint k, the bodies that joint k moves but no later joint in the chain does.
    Requires each joint's body to be a descendant of the previous joint's body.
    """
    jbody = [int(model.jnt_bodyid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)])
             for j in joint_names]

    def ancestors(b):
        out = []
        while b > 0:
            out.append(b)
            b = int(model.body_parentid[b])
        return out

    for k in range(1, len(jbody)):
        if jbody[k - 1] not in ancestors(jbody[k]):
            raise ModelError(f"joint {joint_names[k]!r} must sit in a body inside the body of "
                             f"joint {joint_names[k - 1]!r}")
    sets = [[] for _ in jbody]
    for b in range(1, model.nbody):
        anc = ancestors(b)
        owner = None
        for k, jb in enumerate(jbody):
            if jb in anc:
                owner = k
        if owner is not None:
            sets[owner].append(b)
    return sets


def mass_scales(mass_scale, bodies: tuple[str, ...], name: str) -> np.ndarray:
    """``mass_scale`` (scalar or one per body) as one factor per body, shape (len(bodies),).

    Raises:
      ModelError: wrong length, or a factor that is not positive and finite.
    """
    scale = real_array(mass_scale, f"{name}: mass_scale", ModelError)
    if scale.ndim == 1 and scale.shape != (len(bodies),):
        raise ModelError(f"{name}: mass_scale must be one number or {len(bodies)}, got {mass_scale!r}")
    scale = np.broadcast_to(scale, (len(bodies),))
    if not np.all(np.isfinite(scale)) or np.any(scale <= 0):
        raise ModelError(f"{name}: mass_scale must be positive and finite, got {mass_scale!r}")
    return scale


def length_scale(value, name: str) -> float:
    """``length_scale`` as one positive finite factor; ModelError otherwise."""
    s = real(value, f"{name}: length_scale", ModelError)
    if not (np.isfinite(s) and s > 0):
        raise ModelError(f"{name}: length_scale must be positive and finite, got {value!r}")
    return s


def scale_lengths(root, scale: float, name: str) -> None:
    """Multiplies every length of a PyMJCF tree by ``scale``, in place (geometric similarity).

    Positions of bodies, joints, inertial frames, geoms, sites, lights and cameras, geom and
    site sizes and ``fromto``, and the bodies' rotational inertias (by ``scale``², at
    unchanged mass). Masses, joint axes, gravity, stiffness and damping are left as they are
    (``mass_scale`` and the models' own variants change those). Meshes are refused: their
    vertices would need MuJoCo's mesh ``scale``, which this does not set.
    """
    if scale == 1.0:
        return
    s = float(scale)

    def mul(el, attr, factor):
        v = getattr(el, attr, None)
        if v is not None:
            setattr(el, attr, np.asarray(v, dtype=float) * factor)

    for tag in ("body", "joint", "light", "camera"):
        for el in root.find_all(tag):
            mul(el, "pos", s)
    for tag in ("geom", "site"):
        for el in root.find_all(tag):
            if tag == "geom" and getattr(el, "type", None) in ("mesh", "hfield", "sdf"):
                raise ModelError(f"{name}: length_scale cannot scale geom {el.name!r} of type {el.type}")
            for attr in ("pos", "size", "fromto"):
                mul(el, attr, s)
    for body in root.find_all("body"):
        inertial = body.inertial
        if inertial is not None:
            mul(inertial, "pos", s)
            mul(inertial, "diaginertia", s * s)
            mul(inertial, "fullinertia", s * s)


def scale_masses(root, bodies: tuple[str, ...], scale) -> None:
    """Multiplies the inertial masses of ``bodies`` in a PyMJCF tree by ``scale``, in place."""
    for body_name, s in zip(bodies, scale):
        body = root.find("body", body_name)
        if s != 1.0:
            body.inertial.mass = float(body.inertial.mass) * float(s)
