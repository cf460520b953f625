"""Checks of a typed scenario before anything is built: finite numbers and the signs of roles.

``load_config`` checks keys and types; this module checks values, on the dataclass after every
override (including the CLI's ``--duration``), so no bad number reaches Drake (where it would
end in a ``Failure at simulator.cc`` abort, a hang or NaN torques):

- every float, in any field or list, is finite (NaN and ±inf are refused everywhere: no
  scenario field means "unbounded");
- the top-level ``duration`` [s] is > 0; ``time_step`` [s] is ≥ 0 (0 = continuous plant);
  fields named ``*_period`` / ``integrator_step`` [s] are > 0, ``period`` ≥ 0 (0 = the plant
  step); ``*duration*`` fields below the top level are ≥ 0;
- gains (``kp``, ``kd``, ``ki`` as a name or a ``_``-separated part of one, ``*_gain``) are ≥ 0:
  a negative gain makes the loop unstable, so it needs ``allow_unstable=True``
  (``--allow-unstable``) for a study that wants it;
- contact stiffnesses (``*_stiffness``) are > 0, dissipations and relaxation times ≥ 0;
- friction coefficients (``mu``, ``*_mu``), ``priorities``, masses, radii, random seeds
  (``seed``), noise deviations (``*_std``) and scale factors (``*_scale``) are ≥ 0;
- a schema can add its own rules in a class attribute ``FIELD_RULES: ClassVar[dict]`` mapping a
  field name to ``(rule, reason)`` with rule ``"positive"``, ``"non_negative"`` or a range
  ``(lowest, highest)`` (e.g. the contact scenarios' ``time_step``: their SAP plant is discrete
  only; counts such as ``disturbance.n_basis``, which would otherwise allocate terabytes).

``logger.signal_period`` must not exceed ``duration`` (one sample gives no metrics).
:func:`CheckInitialPositions` checks a built diagram's initial positions against its plant's
joint limits (refused unless ``allow_unstable``).
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

from primo.systems.core.errors import ConfigError

# The rule of a contact scenario's time_step: its SAP plant is discrete only.
DISCRETE_CONTACT_STEP = (
    "positive",
    "SAP contact is discrete only; a continuous plant would crawl through stiff contact",
)

_GAIN = re.compile(r"(^|_)(kp|kd|ki)(_|$)|(^|_)gain$")
_NON_NEGATIVE_NAMES = {"mu", "priorities", "mass", "radius", "time_step", "period", "seed"}


def _numbers(value, dotted: str):
    """(dotted path, float) for every number inside ``value`` (nested lists included)."""
    if isinstance(value, bool):
        return
    if isinstance(value, (int, float)):
        yield dotted, float(value)
    elif isinstance(value, (list, tuple)):
        for k, item in enumerate(value):
            yield from _numbers(item, f"{dotted}[{k}]")


def _rule_of(schema, name: str, top_level: bool) -> tuple | None:
    """(rule, reason) for field ``name`` of ``schema``, or None; rule: a name or (low, high)."""
    own = getattr(schema, "FIELD_RULES", {}).get(name)
    if own is not None:
        return own
    if top_level and name == "duration":
        return "positive", "the simulated time [s]"
    if name.endswith("_period") or name == "integrator_step":
        return "positive", "a sampling period or step [s]"
    if _GAIN.search(name):
        return "gain", "a feedback gain"
    if name.endswith("_stiffness"):
        return "positive", "a contact stiffness [N/m]"
    if name.endswith(("_dissipation", "_relaxation_time")):
        return "non_negative", "a contact dissipation or relaxation time"
    if (
        name in _NON_NEGATIVE_NAMES
        or name.endswith(("_mu", "_std", "_scale"))
        or "duration" in name
    ):
        return "non_negative", ""
    return None


def _check(value: float, dotted: str, rule, reason: str, allow_unstable: bool) -> None:
    why = f" ({reason})" if reason else ""
    if isinstance(rule, tuple):  # (lowest, highest): a count or an index with a real bound
        low, high = rule
        if not low <= value <= high:
            raise ConfigError(
                f"{dotted} must lie in [{low:g}, {high:g}]{why}, got {value:g}",
                key=dotted,
                value=value,
            )
        return
    if rule == "positive" and not value > 0:
        raise ConfigError(f"{dotted} must be > 0{why}, got {value:g}", key=dotted, value=value)
    if rule == "non_negative" and value < 0:
        raise ConfigError(f"{dotted} must be ≥ 0{why}, got {value:g}", key=dotted, value=value)
    if rule == "gain" and value < 0 and not allow_unstable:
        raise ConfigError(
            f"{dotted} = {value:g} is a negative gain (an unstable loop); "
            "pass --allow-unstable (allow_unstable=True) for a study that wants it",
            key=dotted,
            value=value,
        )


def _validate(obj, path: str, allow_unstable: bool) -> None:
    schema = type(obj)
    for field in dataclasses.fields(obj):
        value = getattr(obj, field.name)
        dotted = f"{path}{field.name}"
        if dataclasses.is_dataclass(value):
            _validate(value, dotted + ".", allow_unstable)
            continue
        if isinstance(value, list) and value and dataclasses.is_dataclass(value[0]):
            for k, item in enumerate(value):
                _validate(item, f"{dotted}[{k}].", allow_unstable)
            continue
        rule = _rule_of(schema, field.name, top_level=not path)
        for where, number in _numbers(value, dotted):
            if not math.isfinite(number):
                raise ConfigError(f"{where} must be finite, got {number}", key=where, value=number)
            if rule is not None:
                _check(number, where, *rule, allow_unstable)


def ValidateScenario(scenario, *, allow_unstable: bool = False) -> None:
    """Raises ConfigError naming the first value of ``scenario`` that breaks a rule above.

    Args:
        scenario: a typed scenario dataclass (after all overrides).
        allow_unstable: accept negative gains (a study of unstable loops).
    """
    _validate(scenario, "", allow_unstable)
    logger, duration = getattr(scenario, "logger", None), getattr(scenario, "duration", None)
    period = getattr(logger, "signal_period", None)
    if period is not None and duration is not None and period > duration:
        raise ConfigError(
            f"logger.signal_period = {period:g} s is longer than the run (duration = "
            f"{duration:g} s): the metrics would have one sample",
            key="logger.signal_period",
            value=period,
        )


def CheckInitialPositions(built, *, allow_unstable: bool = False) -> None:
    """Raises ConfigError if the built diagram's initial q lies outside its plant's joint limits.

    Revolute/prismatic limits only (a free body's quaternion has none); the message names the
    joints, their values and limits.
    """
    q0 = built.initial_q
    if q0 is None or allow_unstable:
        return
    plant = built.plant
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    q0 = np.asarray(q0, dtype=float)
    # A state that a builder settled against a limit sits a compliance of SAP's limit
    # constraint beyond it (≈ 1e-9 rad); a user's value outside is off by much more.
    tolerance = 1e-6  # [rad or m]
    outside = np.flatnonzero((q0 < lower - tolerance) | (q0 > upper + tolerance))
    if outside.size == 0:
        return
    names = {}
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        for k in range(joint.num_positions()):
            instance = plant.GetModelInstanceName(joint.model_instance())
            names[joint.position_start() + k] = f"{instance}/{joint.name()}"
    details = ", ".join(
        f"{names.get(i, f'q[{i}]')} = {q0[i]:.6g} not in [{lower[i]:.6g}, {upper[i]:.6g}]"
        for i in outside[:6]
    )
    raise ConfigError(
        f"the initial positions are outside the joint limits: {details} [rad or m]; set "
        "initial_q (start_q) within them, or pass --allow-unstable",
        key="initial_q",
        value=q0[outside].tolist(),
    )
