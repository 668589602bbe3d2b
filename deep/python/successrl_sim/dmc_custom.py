"""The 11 DeepMind-Control tasks of TD-MPC2's MT80 set that dm_control does not ship.

This is our own implementation. The task definitions (reward formulas, thresholds,
speeds, geometry, episode lengths) follow TD-MPC2's ``tdmpc2/envs/tasks/``; the code
here is written from those definitions on top of dm_control's own domains
(``dm_control.suite.<domain>``: its Physics classes, base tasks, initial-state
sampling and observations). Models are dm_control's installed XML files, edited at
load time where TD-MPC2's model differs.

Notation: ``tol(x, lo, hi, margin, v, sigmoid)`` is ``dm_control.utils.rewards.tolerance``
with bounds ``(lo, hi)``, ``margin`` and ``value_at_margin=v``; the default sigmoid is
gaussian with v=0.1. ``speed`` is the torso-subtree linear x velocity (the
``torso_subtreelinvel`` sensor) of the walker / cheetah / hopper. Every episode is
1000 control steps long at the default time limit.

walker-walk-backwards, walker-run-backwards
    dm_control's walker with the speed term mirrored. stand = (3*tol(torso_z, 1.2, inf,
    margin 0.6) + (1 + torso_upright)/2) / 4; move = tol(-speed, S, inf, margin S/2,
    v 0.5, linear); reward = stand * (5*move + 1) / 6, with S = 1 m/s (walk) or
    8 m/s (run). 25 s at control timestep 0.025 s. Obs: orientations 14, height (),
    velocity 9 (24 floats). Model: dm_control's walker.xml with the floor plane's
    half-length raised from 250 to 500 (it extends behind the start too; a plane
    collides as infinite anyway, so this only changes rendering).
cheetah-run-backwards
    reward = tol(-speed, 8, inf, margin 8, v 0, linear), i.e. rises linearly from 0 at
    rest to 1 at 8 m/s backwards (0.8 x dm_control's run speed of 10).
cheetah-run-front, cheetah-run-back
    Run on one pair of legs with the other foot held up; the raised foot is the back
    foot ``bfoot`` for run-front and the front foot ``ffoot`` for run-back.
    up = (3*tol(foot_z, 1.2, inf, margin 0.6) + 2*tol(torso_z, 1.2, inf, margin 0.6))/5
    (z = body-frame height, gaussian); run = tol(speed, 6, inf, margin 6, v 0, linear)
    (6 m/s = 0.6 x run speed); reward = up * (5*run + 1) / 6.
cheetah-jump
    Mean of "stand on front legs" and "stand on back legs": for each raised foot f in
    (bfoot, ffoot), stand_f = (5*tol((torso_z + f_z)/2, 1.2, inf, margin 0.6)
    + still)/6 with still = tol(speed, -0.5, 0.5, margin 0.5, v 0, linear);
    reward = (stand_bfoot + stand_ffoot)/2. So: get the whole body high, don't drift.
    All cheetah tasks: dm_control's cheetah (random limited joints, 200 settling
    steps), 10 s at the physics timestep 0.01 s, obs position 8 + velocity 9 (17).
    Model: dm_control's cheetah.xml with the ground half-length 100 -> 200 (render
    only, as for the walker).
hopper-hop-backwards
    reward = tol(height, 0.6, 2) * tol(-speed, 1, inf, margin 0.5, v 0.5, linear):
    dm_control's hop with the direction flipped and the speed target halved (1 m/s
    instead of 2, margin 0.5 instead of 1). height = torso COM z - foot COM z; the
    first factor has no margin (it is 1 inside [0.6, 2], else 0). 20 s at 0.02 s;
    obs position 6 + velocity 7 + touch 2 (15). Model: dm_control's hopper.xml as is.
reacher-three-easy, reacher-three-hard
    dm_control's Reacher task (sparse reward 1 iff |finger - target| <= target radius +
    finger radius 0.01; target radius 0.05 easy, 0.015 hard; joints sampled uniformly
    in range, unlimited ones in [-pi, pi]; target at angle U[0, 2pi), radius
    U[0.05, 0.20]) on a three-link arm: dm_control's reacher.xml rebuilt as
    shoulder0 (unlimited) -> link 0.09 -> shoulder1 (+-80 deg) -> link 0.09 -> wrist
    (+-80 deg, was +-160) -> hand (capsule 0.1 long as before) with the finger 0.09
    along it (was 0.12); all links capsules of radius 0.01; a motor per joint (gear
    0.05). Reach 0.27 m. 20 s at the physics timestep 0.02 s; obs position 3 +
    to_target 2 + velocity 3 (8); action 3.
cup-spin
    Ball-in-cup with the reward for swinging the ball around the cup.
    reward = (1 - in_target) * (tol(d, 0.5, inf, margin 0.25, v 0.5, linear)
    + 2*tol(|v_ball|, 6, inf, margin 3, v 0.5, linear)) / 3, with d = distance from the
    ball centre to the cup's target site (x-z plane) and v_ball the ball's (x, z) joint
    velocity. The start differs from catch: with probability 0.1 any collision-free
    ball position is accepted, otherwise positions are redrawn until the ball starts
    inside the cup. 20 s at 0.02 s; obs position 4 + velocity 4 (8). Model:
    dm_control's ball_in_cup.xml as is. Note the 0.3 m string keeps d <= ~0.36, so the
    distance term tops out near 0.72 and the reward near 0.91, as in the definition.
pendulum-spin
    dm_control's pendulum swing-up start (angle U[-pi, pi)) with
    reward = tol(|angular velocity|, 9, inf, margin 4.5, v 0.5, linear): 1 at >= 9 rad/s
    in either direction, 0.5 at 4.5, 0 at rest. 20 s at the physics timestep 0.02 s;
    obs orientation 2 + velocity 1 (3). Model: dm_control's pendulum.xml as is.

Not part of this module: TD-MPC2's wrappers around the environment (actions rescaled
to [-1, 1], every action repeated twice, 500 agent steps per episode).
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Callable

import numpy as np
from dm_control.rl import control
from dm_control.suite import ball_in_cup, base, cheetah, common, hopper, pendulum, reacher, walker
from dm_control.utils import rewards

__all__ = ["CUSTOM_TASKS", "load"]

_INF = float("inf")


def _ramp(x, lower: float, upper: float, margin: float, value_at_margin: float) -> float:
    """`rewards.tolerance` with a linear fall-off outside ``[lower, upper]``."""
    return rewards.tolerance(
        x, bounds=(lower, upper), margin=margin, value_at_margin=value_at_margin, sigmoid="linear"
    )


# --------------------------------------------------------------------------- models


def _edited_model(filename: str, edit: Callable[[ET.Element], None] | None = None):
    """dm_control's model `filename` (optionally edited) and the suite's common assets."""
    xml = common.read_model(filename)
    if edit is not None:
        root = ET.fromstring(xml)
        edit(root)
        xml = ET.tostring(root, encoding="unicode")
    return xml, common.ASSETS


def _named(parent: ET.Element, tag: str, name: str) -> ET.Element:
    found = parent.find(f"{tag}[@name='{name}']")
    if found is None:
        raise RuntimeError(f"dm_control model has no <{tag} name='{name}'> where expected")
    return found


def _stretch_plane(geom_name: str, half_length: float) -> Callable[[ET.Element], None]:
    """An edit that sets the x half-size of the plane geom `geom_name`."""

    def edit(root: ET.Element) -> None:
        plane = _named(root.find("worldbody"), "geom", geom_name)
        sizes = plane.get("size").split()
        sizes[0] = f"{half_length:g}"
        plane.set("size", " ".join(sizes))

    return edit


_REACHER3_LINK = 0.09  # length of each of the two upper links, and of hand joint -> finger
_REACHER3_RANGE = "-80 80"  # degrees (dm_control's compiler default), both limited joints


def _along_x(length: float) -> str:
    return f"0 0 0 {length:g} 0 0"


def _three_link_arm(root: ET.Element) -> None:
    """Turns dm_control's two-link reacher into the three-link one.

    dm_control: world -> arm [shoulder, 0.12 link] -> hand [wrist +-160] -> finger at
    0.12. Result: world -> arm0 [shoulder0, 0.09 link] -> arm1 [shoulder1 +-80, 0.09
    link] -> hand [wrist +-80] -> finger at 0.09 (the hand capsule keeps its 0.1).
    """
    root.set("model", "three-link planar reacher")
    world = root.find("worldbody")

    first = _named(world, "body", "arm")
    first.set("name", "arm0")
    first_geom = _named(first, "geom", "arm")
    first_geom.set("name", "arm0")
    first_geom.set("fromto", _along_x(_REACHER3_LINK))
    _named(first, "joint", "shoulder").set("name", "shoulder0")

    hand = _named(first, "body", "hand")
    first.remove(hand)
    middle = ET.SubElement(first, "body", {"name": "arm1", "pos": f"{_REACHER3_LINK:g} 0 0"})
    ET.SubElement(
        middle,
        "geom",
        {
            "name": "arm1",
            "type": "capsule",
            "fromto": _along_x(_REACHER3_LINK),
            "size": first_geom.get("size"),
            "material": first_geom.get("material"),
        },
    )
    ET.SubElement(middle, "joint", {"name": "shoulder1", "limited": "true", "range": _REACHER3_RANGE})
    middle.append(hand)
    hand.set("pos", f"{_REACHER3_LINK:g} 0 0")
    _named(hand, "joint", "wrist").set("range", _REACHER3_RANGE)
    _named(hand, "body", "finger").set("pos", f"{_REACHER3_LINK:g} 0 0")

    motors = root.find("actuator")
    base_motor = _named(motors, "motor", "shoulder")
    base_motor.set("name", "shoulder0")
    base_motor.set("joint", "shoulder0")
    position = list(motors).index(base_motor) + 1
    motors.insert(position, ET.Element("motor", {"name": "shoulder1", "joint": "shoulder1"}))


@functools.lru_cache(maxsize=None)
def _model(domain: str):
    if domain == "walker":
        return _edited_model("walker.xml", _stretch_plane("floor", 500))
    if domain == "cheetah":
        return _edited_model("cheetah.xml", _stretch_plane("ground", 200))
    if domain == "reacher3":
        return _edited_model("reacher.xml", _three_link_arm)
    return _edited_model(f"{domain}.xml")


# ---------------------------------------------------------------------------- tasks


class _WalkerBackwards(walker.PlanarWalker):
    """Planar walker rewarded for moving in -x at `move_speed` or faster."""

    def get_reward(self, physics):
        height_ok = rewards.tolerance(
            physics.torso_height(), bounds=(walker._STAND_HEIGHT, _INF), margin=walker._STAND_HEIGHT / 2
        )
        upright = (1 + physics.torso_upright()) / 2
        posture = (3 * height_ok + upright) / 4
        backwards = _ramp(-physics.horizontal_velocity(), self._move_speed, _INF, self._move_speed / 2, 0.5)
        return posture * (5 * backwards + 1) / 6


_CHEETAH_HIGH = 1.2  # height (m) at or above which a cheetah body counts as raised
_CHEETAH_JUMP_DRIFT = 0.5  # |speed| (m/s) tolerated while jumping


def _cheetah_raised(z) -> float:
    return rewards.tolerance(z, bounds=(_CHEETAH_HIGH, _INF), margin=_CHEETAH_HIGH / 2)


def _body_z(physics, body: str) -> float:
    return physics.named.data.xpos[body, "z"]


class _CheetahRunBackwards(cheetah.Cheetah):
    def __init__(self, speed: float, random=None):
        self._speed = speed
        super().__init__(random=random)

    def get_reward(self, physics):
        return _ramp(-physics.speed(), self._speed, _INF, self._speed, 0.0)


class _CheetahRunRaisedFoot(cheetah.Cheetah):
    """Run forwards at `speed` with body `raised_foot` (and the torso) held up high."""

    def __init__(self, raised_foot: str, speed: float, random=None):
        self._raised_foot = raised_foot
        self._speed = speed
        super().__init__(random=random)

    def get_reward(self, physics):
        foot_up = _cheetah_raised(_body_z(physics, self._raised_foot))
        torso_up = _cheetah_raised(_body_z(physics, "torso"))
        lifted = (3 * foot_up + 2 * torso_up) / 5
        running = _ramp(physics.speed(), self._speed, _INF, self._speed, 0.0)
        return lifted * (5 * running + 1) / 6


class _CheetahJump(cheetah.Cheetah):
    """Average of balancing on the front legs and on the back legs, without drifting."""

    def get_reward(self, physics):
        still = _ramp(physics.speed(), -_CHEETAH_JUMP_DRIFT, _CHEETAH_JUMP_DRIFT, _CHEETAH_JUMP_DRIFT, 0.0)
        torso_z = _body_z(physics, "torso")
        balance = [
            (5 * _cheetah_raised((torso_z + _body_z(physics, foot)) / 2) + still) / 6
            for foot in ("bfoot", "ffoot")
        ]
        return sum(balance) / 2


class _HopperHopBackwards(hopper.Hopper):
    """Hop in -x at half of dm_control's hop speed (1 m/s), upright."""

    def __init__(self, random=None):
        super().__init__(hopping=True, random=random)

    def get_reward(self, physics):
        upright = rewards.tolerance(physics.height(), (hopper._STAND_HEIGHT, 2))
        target = hopper._HOP_SPEED / 2
        backwards = _ramp(-physics.speed(), target, _INF, target / 2, 0.5)
        return upright * backwards


_CUP_SPIN_DISTANCE = 0.5  # ball-to-target distance (m) for full distance credit
_CUP_SPIN_SPEED = 6.0  # ball speed (m/s) for full speed credit
_CUP_SPIN_FREE_START = 0.1  # chance the ball may start anywhere collision-free


class _CupSpin(ball_in_cup.BallInCup):
    """Swing the ball around the cup: far from the cup's centre, fast, not inside."""

    def initialize_episode(self, physics):
        anywhere = self.random.uniform() < _CUP_SPIN_FREE_START
        while True:
            physics.named.data.qpos["ball_x"] = self.random.uniform(-0.2, 0.2)
            physics.named.data.qpos["ball_z"] = self.random.uniform(0.2, 0.5)
            physics.after_reset()
            if physics.data.ncon == 0 and (anywhere or physics.in_target()):
                break
        # Skip BallInCup's own placement; finish as every dm_control task does.
        base.Task.initialize_episode(self, physics)

    def get_reward(self, physics):
        distance = np.linalg.norm(physics.ball_to_target())
        ball_speed = np.linalg.norm(physics.named.data.qvel[["ball_x", "ball_z"]])
        far = _ramp(distance, _CUP_SPIN_DISTANCE, _INF, _CUP_SPIN_DISTANCE / 2, 0.5)
        fast = _ramp(ball_speed, _CUP_SPIN_SPEED, _INF, _CUP_SPIN_SPEED / 2, 0.5)
        return (1 - physics.in_target()) * (far + 2 * fast) / 3


_PENDULUM_SPIN_RATE = 9.0  # rad/s


class _PendulumSpin(pendulum.SwingUp):
    """Spin the pole at 9 rad/s or more, either direction."""

    def get_reward(self, physics):
        rate = abs(float(physics.angular_velocity()[0]))
        return _ramp(rate, _PENDULUM_SPIN_RATE, _INF, _PENDULUM_SPIN_RATE / 2, 0.5)


# ------------------------------------------------------------------------- registry


@dataclass(frozen=True)
class _Spec:
    model: str  # key for _model
    physics: type
    task: Callable[[object], base.Task]  # random -> task
    time_limit: float  # seconds
    control_timestep: float | None  # None: one physics step per control step


_SPECS: dict[str, _Spec] = {
    "walker-walk-backwards": _Spec(
        "walker", walker.Physics,
        lambda r: _WalkerBackwards(move_speed=walker._WALK_SPEED, random=r),
        walker._DEFAULT_TIME_LIMIT, walker._CONTROL_TIMESTEP,
    ),
    "walker-run-backwards": _Spec(
        "walker", walker.Physics,
        lambda r: _WalkerBackwards(move_speed=walker._RUN_SPEED, random=r),
        walker._DEFAULT_TIME_LIMIT, walker._CONTROL_TIMESTEP,
    ),
    "cheetah-run-backwards": _Spec(
        "cheetah", cheetah.Physics,
        lambda r: _CheetahRunBackwards(speed=0.8 * cheetah._RUN_SPEED, random=r),
        cheetah._DEFAULT_TIME_LIMIT, None,
    ),
    "cheetah-run-front": _Spec(
        "cheetah", cheetah.Physics,
        lambda r: _CheetahRunRaisedFoot("bfoot", speed=0.6 * cheetah._RUN_SPEED, random=r),
        cheetah._DEFAULT_TIME_LIMIT, None,
    ),
    "cheetah-run-back": _Spec(
        "cheetah", cheetah.Physics,
        lambda r: _CheetahRunRaisedFoot("ffoot", speed=0.6 * cheetah._RUN_SPEED, random=r),
        cheetah._DEFAULT_TIME_LIMIT, None,
    ),
    "cheetah-jump": _Spec(
        "cheetah", cheetah.Physics, lambda r: _CheetahJump(random=r), cheetah._DEFAULT_TIME_LIMIT, None,
    ),
    "hopper-hop-backwards": _Spec(
        "hopper", hopper.Physics, lambda r: _HopperHopBackwards(random=r),
        hopper._DEFAULT_TIME_LIMIT, hopper._CONTROL_TIMESTEP,
    ),
    "reacher-three-easy": _Spec(
        "reacher3", reacher.Physics, lambda r: reacher.Reacher(target_size=reacher._BIG_TARGET, random=r),
        reacher._DEFAULT_TIME_LIMIT, None,
    ),
    "reacher-three-hard": _Spec(
        "reacher3", reacher.Physics, lambda r: reacher.Reacher(target_size=reacher._SMALL_TARGET, random=r),
        reacher._DEFAULT_TIME_LIMIT, None,
    ),
    "cup-spin": _Spec(
        "ball_in_cup", ball_in_cup.Physics, lambda r: _CupSpin(random=r),
        ball_in_cup._DEFAULT_TIME_LIMIT, ball_in_cup._CONTROL_TIMESTEP,
    ),
    "pendulum-spin": _Spec(
        "pendulum", pendulum.Physics, lambda r: _PendulumSpin(random=r), pendulum._DEFAULT_TIME_LIMIT, None,
    ),
}

CUSTOM_TASKS: tuple[str, ...] = (
    "walker-walk-backwards",
    "walker-run-backwards",
    "cheetah-run-backwards",
    "cheetah-run-front",
    "cheetah-run-back",
    "cheetah-jump",
    "hopper-hop-backwards",
    "reacher-three-easy",
    "reacher-three-hard",
    "cup-spin",
    "pendulum-spin",
)
assert set(CUSTOM_TASKS) == set(_SPECS)


def load(name: str, seed: int, time_limit: float | None = None):
    """Returns a dm_control `control.Environment` (like dm_control.suite.load would) for one of CUSTOM_TASKS, with task random=seed.

    `time_limit` is in seconds; None gives the task's default (1000 control steps for
    every task here).
    """
    spec = _SPECS.get(name)
    if spec is None:
        raise ValueError(f"unknown custom DMC task {name!r}; known: {', '.join(CUSTOM_TASKS)}")
    physics = spec.physics.from_xml_string(*_model(spec.model))
    task = spec.task(seed)
    extra = {} if spec.control_timestep is None else {"control_timestep": spec.control_timestep}
    return control.Environment(
        physics, task, time_limit=spec.time_limit if time_limit is None else time_limit, **extra
    )
