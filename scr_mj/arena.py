"""MJCF model of the crowd arena: a robot and N humans as planar discs with velocity servos.

`assets/arena.xml` holds what every arena shares (floor, lights, cameras). `build_arena_xml`
adds, for a given crowd size and dynamics mode, one body per agent on two slide joints (x, y)
carrying a vertical capsule (a disc of the agent's radius seen from above; capsule-capsule
contacts are analytic, about 5x cheaper than cylinder-cylinder ones),
two velocity actuators per agent and a goal marker site per agent. Element names are
snake_case with an index suffix (``human_3``, ``human_x_3``, ``human_vx_3``, ``human_goal_3``);
the robot's have none (``robot``, ``robot_x``, ``robot_vx``, ``robot_goal``).

Dynamics modes:

* ``dynamic``: each axis is driven by a MuJoCo velocity servo (force ``kv * (v_cmd - v)``) with a
  force limit ``mass * max_accel``, so an agent accelerates at most ``max_accel`` per axis. Agent
  discs collide with each other (frictionless, condim 1): bodies push each other. Physics steps
  at ``DYNAMIC_TIMESTEP``.
* ``kinematic``: contacts are disabled and the task sets every agent's joint velocity to its
  command at the start of each control step; the (unlimited) servo then holds it exactly, so
  positions follow CrowdNav's ``p += v * dt``. Overlaps are detected geometrically by the task.

Human models (`HUMAN_MODELS`): ORCA humans (``"orca"``) and kinematic Social Force humans
(``"sfm"``) have the velocity servos above. In dynamic mode the force models' humans are pushed
by their forces instead: two ``<motor>`` actuators (``human_fx_i``, ``human_fy_i``, gear 1: the
control is the force in N along world x and y) on the same slide joints, with the velocity
servo's force limit ``mass * max_accel``. Headed Social Force humans (``"hsfm"``) also turn:
a yaw hinge ``human_yaw_i`` (in kinematic mode without an actuator, the task sets its angle;
in dynamic mode with a motor ``human_tau_i``, the torque in N m, unlimited) and a small
marker ``human_nose_i`` on the front of the head (no contacts, no mass) that shows the heading.
"""

from __future__ import annotations

import colorsys
import dataclasses
from importlib import resources

import numpy as np
from lxml import etree

from scr_mj import validation

#: Physics step of the dynamic mode (10 substeps per 0.25 s control step).
DYNAMIC_TIMESTEP = 0.025
#: Physics step of the kinematic mode: motion is piecewise linear, so one step per control step
#: is exact (the task computes the continuous minimum distance analytically).
KINEMATIC_TIMESTEP = 0.25
DYNAMICS_MODES = ("dynamic", "kinematic")
#: The human behaviour models: ORCA, the Social Force Model, the headed Social Force Model.
HUMAN_MODELS = ("orca", "sfm", "hsfm")

ROBOT_COLOR = (1.0, 0.55, 0.1, 1.0)
OBSTACLE_COLOR = (0.45, 0.45, 0.48, 1.0)
#: Height of the static pillars (m; their radius is set per episode).
OBSTACLE_HEIGHT = 1.2
ROBOT_GOAL_COLOR = (0.85, 0.1, 0.1, 1.0)


@dataclasses.dataclass(frozen=True)
class AgentBody:
    """Physical parameters of one kind of agent (robot or human).

    Attributes:
        radius: disc radius in metres (CrowdNav: 0.3 for everyone).
        height: height of the capsule in metres.
        mass: body mass in kg.
        max_accel: per-axis acceleration limit of the velocity servo in m/s^2 (dynamic mode).
        servo_time_constant: time constant mass / kv of the servo in s, i.e. how fast the
            velocity error decays once the force is below its limit (dynamic mode).
    """

    radius: float
    height: float
    mass: float
    max_accel: float
    servo_time_constant: float = 0.05


#: A walking adult: 70 kg; pedestrians start, stop and swerve at up to about 2-3 m/s^2, so
#: 3 m/s^2 per axis (reaching 1 m/s from rest in 0.33 s) is a generous but plausible limit.
HUMAN_BODY = AgentBody(radius=0.3, height=1.7, mass=70.0, max_accel=3.0)
#: A small holonomic service robot: 30 kg, 2 m/s^2 per axis (0.5 s from rest to 1 m/s), in the
#: range of indoor mobile bases whose drives are tuned for people around them.
ROBOT_BODY = AgentBody(radius=0.3, height=0.8, mass=30.0, max_accel=2.0)

# Kinematic servos: the command is set as the joint velocity, so the servo only has to keep
# it; a gain this large (and no force limit) keeps it against any residual force.
_KINEMATIC_KV = 1.0e6
#: Range of every velocity servo's command (m/s per axis), well above any v_pref the scenes draw
#: (at most 1.5); a task refuses preferred speeds and human velocities beyond it.
CONTROL_LIMIT = 3.0


def human_color(index: int, num_humans: int) -> tuple[float, float, float, float]:
    """Distinct colour of human `index` among `num_humans` (hues spread evenly, robot-free)."""
    # Hues from cyan through blue, purple and green keep clear of the robot's orange.
    hue = (0.25 + 0.65 * index / max(num_humans, 1)) % 1.0
    r, g, b = colorsys.hsv_to_rgb(hue, 0.65, 0.85)
    return (r, g, b, 1.0)


def _fmt(*values: float) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _add_agent(worldbody, actuator, name: str, suffix: str, body: AgentBody, rgba, dynamics: str,
               motors: bool = False, yaw: bool = False):
    """Adds one agent body, its actuators and its goal site (`motors`: force motors instead
    of velocity servos; `yaw`: a yaw hinge and a heading marker, with a torque motor if
    `motors`)."""
    z = body.height / 2
    agent = etree.SubElement(worldbody, "body", name=f"{name}{suffix}", pos=_fmt(0, 0, z))
    for axis, vec in (("x", "1 0 0"), ("y", "0 1 0")):
        etree.SubElement(
            agent, "joint", name=f"{name}_{axis}{suffix}", type="slide", axis=vec,
            damping="0", armature="0", limited="false",
        )
    if yaw:
        etree.SubElement(agent, "joint", name=f"{name}_yaw{suffix}", type="hinge",
                         axis="0 0 1", damping="0", armature="0", limited="false")
    half = max(body.height / 2 - body.radius, 0.01)
    etree.SubElement(
        agent, "geom", name=f"{name}_geom{suffix}", type="capsule",
        size=_fmt(body.radius, half), mass=_fmt(body.mass),
        rgba=_fmt(*rgba),
        contype="1", conaffinity="1", condim="1", friction="0 0 0",
    )
    if yaw:
        etree.SubElement(
            agent, "geom", name=f"{name}_nose{suffix}", type="sphere", size=_fmt(0.08),
            pos=_fmt(0.7 * body.radius, 0, half + body.radius * 0.8), mass="0",
            rgba=_fmt(0.15, 0.15, 0.15, 1), contype="0", conaffinity="0",
        )
    goal_rgba = ROBOT_GOAL_COLOR if name == "robot" else (rgba[0], rgba[1], rgba[2], 0.6)
    etree.SubElement(
        worldbody, "site", name=f"{name}_goal{suffix}", type="cylinder",
        size=_fmt(0.12 if name == "robot" else 0.08, 0.005), pos=_fmt(0, 0, 0.006),
        rgba=_fmt(*goal_rgba),
    )
    if motors:
        force = body.mass * body.max_accel
        for axis in ("x", "y"):
            etree.SubElement(actuator, "motor", name=f"{name}_f{axis}{suffix}",
                             joint=f"{name}_{axis}{suffix}", gear="1", ctrllimited="false",
                             forcelimited="true", forcerange=_fmt(-force, force))
        if yaw:
            etree.SubElement(actuator, "motor", name=f"{name}_tau{suffix}",
                             joint=f"{name}_yaw{suffix}", gear="1", ctrllimited="false")
        return
    if dynamics == "dynamic":
        kv = body.mass / body.servo_time_constant
        force = body.mass * body.max_accel
        limits = dict(forcelimited="true", forcerange=_fmt(-force, force))
    else:
        kv = _KINEMATIC_KV
        limits = dict(forcelimited="false")
    for axis in ("x", "y"):
        etree.SubElement(
            actuator, "velocity", name=f"{name}_v{axis}{suffix}", joint=f"{name}_{axis}{suffix}",
            kv=_fmt(kv), ctrllimited="true", ctrlrange=_fmt(-CONTROL_LIMIT, CONTROL_LIMIT),
            **limits,
        )


def build_arena_xml(
    num_humans: int,
    dynamics: str = "dynamic",
    robot_body: AgentBody = ROBOT_BODY,
    human_body: AgentBody = HUMAN_BODY,
    num_obstacles: int = 0,
    human_model: str = "orca",
) -> str:
    """Returns the MJCF string of an arena with one robot and `num_humans` humans.

    Args:
        num_humans: number of human bodies in the model (the task's maximum crowd size).
        dynamics: ``"dynamic"`` or ``"kinematic"`` (see the module docstring).
        robot_body: physical parameters of the robot.
        human_body: physical parameters of every human (per-episode radii are set on the
            compiled model by the task).
        num_obstacles: static pillars (bodies ``obstacle_0``, ... without joints, each with
            a vertical capsule ``obstacle_geom_0``, ...) that agents collide with; the task
            places and sizes them per episode.
        human_model: one of `HUMAN_MODELS`: which actuators and joints the humans get (see
            the module docstring; ``"orca"``: velocity servos only).

    Raises:
        ValueError: on an unknown dynamics mode or human model, or a negative crowd size or
            obstacle count.
    """
    validation.choice("dynamics", dynamics, DYNAMICS_MODES)
    validation.choice("human_model", human_model, HUMAN_MODELS)
    motors = human_model != "orca" and dynamics == "dynamic"
    yaw = human_model == "hsfm"
    num_humans = validation.integer("num_humans", num_humans, minimum=0)
    num_obstacles = validation.integer("num_obstacles", num_obstacles, minimum=0)
    text = resources.files("scr_mj.assets").joinpath("arena.xml").read_bytes()
    root = etree.fromstring(text)
    option = root.find("option")
    if dynamics == "dynamic":
        option.set("timestep", _fmt(DYNAMIC_TIMESTEP))
    else:
        option.set("timestep", _fmt(KINEMATIC_TIMESTEP))
        etree.SubElement(option, "flag", contact="disable")
    worldbody = root.find("worldbody")
    actuator = etree.SubElement(root, "actuator")
    _add_agent(worldbody, actuator, "robot", "", robot_body, ROBOT_COLOR, dynamics)
    for i in range(num_humans):
        _add_agent(
            worldbody, actuator, "human", f"_{i}", human_body, human_color(i, num_humans),
            dynamics, motors=motors, yaw=yaw,
        )
    for k in range(num_obstacles):
        # One static body per pillar: moving a body is safe, whereas the world body's collision
        # tree (midphase) would keep static geoms where they were compiled.
        half = OBSTACLE_HEIGHT / 2
        pillar = etree.SubElement(worldbody, "body", name=f"obstacle_{k}", pos=_fmt(0, 0, half))
        etree.SubElement(
            pillar, "geom", name=f"obstacle_geom_{k}", type="capsule",
            size=_fmt(0.3, half - 0.3), rgba=_fmt(*OBSTACLE_COLOR),
            contype="1", conaffinity="1", condim="1", friction="0 0 0",
        )
    return etree.tostring(root, pretty_print=True).decode()


def set_agent_radii(model, geoms, radii) -> None:
    """Sets the disc radii of the agent geoms `geoms` of a compiled arena (`mujoco.MjModel`, or
    an object with its ``geom_size`` and ``geom_rbound`` arrays, which may carry leading
    scene axes as `radii` then does), and their collision bounding radii."""
    radii = np.asarray(radii, dtype=float)
    model.geom_size[..., geoms, 0] = radii
    # Agents are vertical capsules: the bounding sphere reaches a cap's tip.
    model.geom_rbound[..., geoms] = radii + model.geom_size[..., geoms, 1]


def place_obstacles(model, bodies, geoms, obstacles) -> None:
    """Places and sizes the pillars of a compiled arena (`mujoco.MjModel`, or an object with its
    ``body_pos``, ``geom_size``, ``geom_rbound`` and ``geom_aabb`` arrays, which may carry
    leading scene axes as `obstacles` then does): (M, 3) rows (x, y, radius) for the pillar
    bodies / geoms of `agent_elements` (they move at the next kinematics pass)."""
    obstacles = np.asarray(obstacles, dtype=float)
    obstacles = obstacles.reshape(obstacles.shape[:-2] + (len(geoms), 3))
    model.body_pos[..., bodies, :2] = obstacles[..., :2]
    model.geom_size[..., geoms, 0] = obstacles[..., 2]
    # Bounding sphere and box of a vertical capsule (the cap's tip).
    model.geom_rbound[..., geoms] = obstacles[..., 2] + model.geom_size[..., geoms, 1]
    model.geom_aabb[..., geoms, 3:5] = obstacles[..., 2:3]
    model.geom_aabb[..., geoms, 5] = obstacles[..., 2] + model.geom_size[..., geoms, 1]


def agent_elements(model) -> dict:
    """Ids and addresses of every agent's elements in a compiled arena (`mujoco.MjModel`).

    Returns a dict, robot first: ``names`` (``robot``, ``human_0``, ...), and int arrays
    ``qpos`` and ``qvel`` (addresses of the x then y joint of each agent), ``ctrl`` (their
    actuators: velocity servos, or the force motors of force-model humans),
    ``geoms`` and ``sites`` (goal markers); ``obstacle_bodies`` and ``obstacle_geoms``,
    the static pillars'; ``motors`` (bool, (1 + H,)) which agents have force motors;
    ``yaw_qpos``, ``yaw_qvel`` (the humans' yaw hinges, empty if they have none) and
    ``yaw_ctrl`` (their torque motors, empty if none); ``bodies`` the agents' body ids.

    Raises:
        ValueError: if the model lacks an element an arena has.
    """
    import mujoco  # on use: rendering imports this module before it picks mujoco's GL backend

    def find(kind, name):
        index = mujoco.mj_name2id(model, kind, name)
        if index < 0:
            raise ValueError(f"the model has no element named {name!r}: not a crowd arena")
        return index

    names = ["robot"]
    while mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"human_{len(names) - 1}") >= 0:
        names.append(f"human_{len(names) - 1}")
    out = {"names": names, "qpos": [], "qvel": [], "ctrl": [], "geoms": [], "sites": [],
           "motors": [], "yaw_qpos": [], "yaw_qvel": [], "yaw_ctrl": [], "bodies": []}
    actuator = mujoco.mjtObj.mjOBJ_ACTUATOR
    for name in names:
        kind, _, index = name.partition("_")
        suffix = f"_{index}" if index else ""
        motor = mujoco.mj_name2id(model, actuator, f"{kind}_fx{suffix}") >= 0
        out["motors"].append(motor)
        out["bodies"].append(find(mujoco.mjtObj.mjOBJ_BODY, name))
        for axis in ("x", "y"):
            joint = find(mujoco.mjtObj.mjOBJ_JOINT, f"{kind}_{axis}{suffix}")
            out["qpos"].append(int(model.jnt_qposadr[joint]))
            out["qvel"].append(int(model.jnt_dofadr[joint]))
            out["ctrl"].append(find(actuator, f"{kind}_{'f' if motor else 'v'}{axis}{suffix}"))
        yaw = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{kind}_yaw{suffix}")
        if yaw >= 0:
            out["yaw_qpos"].append(int(model.jnt_qposadr[yaw]))
            out["yaw_qvel"].append(int(model.jnt_dofadr[yaw]))
            tau = mujoco.mj_name2id(model, actuator, f"{kind}_tau{suffix}")
            if tau >= 0:
                out["yaw_ctrl"].append(tau)
        out["geoms"].append(find(mujoco.mjtObj.mjOBJ_GEOM, f"{kind}_geom{suffix}"))
        out["sites"].append(find(mujoco.mjtObj.mjOBJ_SITE, f"{kind}_goal{suffix}"))
    out["obstacle_bodies"], out["obstacle_geoms"] = [], []
    while (body := mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY,
                                     f"obstacle_{len(out['obstacle_bodies'])}")) >= 0:
        k = len(out["obstacle_bodies"])
        out["obstacle_bodies"].append(body)
        out["obstacle_geoms"].append(find(mujoco.mjtObj.mjOBJ_GEOM, f"obstacle_geom_{k}"))
    return {key: value if key == "names" else np.array(value, dtype=bool if key == "motors"
                                                        else int)
            for key, value in out.items()}
