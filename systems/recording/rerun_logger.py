"""A publish-only LeafSystem that records a simulation to rerun (an .rrd file or a live viewer).

:class:`RerunLogger` writes, on its own ``rerun.RecordingStream`` (never the global one, so
several loggers and tests do not interfere):

- once, as static data: every body's geometry (illustration role, or proximity when a body has
  no illustration geometry) under ``world/<model instance>/<body>/<geometry>``, with the pose
  X_BG of the geometry in its body frame;
- at every publish (periodic, ``period`` [s]) on the timeline ``sim_time`` (a duration [s]):
  every body's pose X_WB as a ``Transform3D`` on ``world/<model instance>/<body>``, the plant
  state [q; v] as the scalar series ``series/state``, the actuation as ``series/torque`` (when
  its port is connected), and each extra named vector port as ``series/<name>``. Each series
  entity holds all the components of its port (one ``Scalars`` row per publish) and names them
  once (static ``SeriesLines``: state/actuator names from the plant, or the names given).

Entity path parts are the Drake names with every character outside ``[A-Za-z0-9_-]`` replaced by
``_``.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import rerun as rr
from pydrake.geometry import (
    Box,
    Capsule,
    Convex,
    Cylinder,
    Ellipsoid,
    HalfSpace,
    Mesh,
    Role,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import DiagramBuilder, EventStatus, LeafSystem

from primo.systems.core.errors import ConfigError, NonFiniteInputError

__all__ = ["AddRerunLogger", "RerunLogger"]

_LOG = logging.getLogger(__name__)

# Mesh files that rerun's Asset3D can load.
_ASSET_EXTENSIONS = (".obj", ".stl", ".glb", ".gltf")
# Drawn extent of a half-space: a thin square slab just below its boundary plane z_G = 0.
_HALF_SPACE_HALF_WIDTH = 5.0  # [m]
_HALF_SPACE_HALF_THICKNESS = 5e-4  # [m]
_DEFAULT_RGBA = (0.8, 0.8, 0.8, 1.0)
_RESERVED_PORTS = ("state", "torque")


def _entity_part(name: str) -> str:
    """A Drake name as one rerun entity path part (no separators or special characters)."""
    return re.sub(r"[^A-Za-z0-9_\-]", "_", name) or "_"


def _transform(X: RigidTransform, scale=None) -> rr.Transform3D:
    """A Drake RigidTransform (and optional per-axis scale) as a rerun Transform3D."""
    return rr.Transform3D(translation=X.translation(), mat3x3=X.rotation().matrix(), scale=scale)


def find_rerun_viewer() -> Path:
    """The rerun viewer executable: on PATH, else next to this Python (a venv's ``bin/``).

    ``make demo`` installs rerun-sdk into ``.venv``, whose ``bin/`` is not on PATH unless the
    venv is activated; rerun's own spawn looks on PATH only.

    Raises:
        ConfigError: no viewer found (names ``logger.rerun_mode`` and what to do).
    """
    import shutil
    import sys

    found = shutil.which("rerun")
    if found:
        return Path(found)
    beside = Path(sys.executable).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    if beside.exists():
        return beside
    raise ConfigError(
        "logger.rerun_mode=viewer: no rerun viewer on PATH nor next to "
        f"{sys.executable}; install rerun-sdk into this environment, or keep "
        "logger.rerun_mode=file and open the recording with `rerun recording.rrd`",
        key="logger.rerun_mode",
        value="viewer",
    )


class RerunLogger(LeafSystem):
    """Records the plant's motion, state, actuation and extra signals to rerun.

    The logger has no state and no outputs; a periodic publish event (and ``ForcedPublish``)
    logs one time point. It evaluates the body poses X_WB on its own plant context built from the
    ``state`` input (``SetPositionsAndVelocities``), so it needs no connection to the plant's
    context; that scratch context makes one logger instance unsafe to publish from two threads.

    Call :meth:`close` after the simulation to flush the recording and finish the file.

    .. pydrake_system::

        name: RerunLogger
        input_ports:
        - state
        - torque (optional)
        - <extra port> ...

    Args:
        plant: the finalized *simulated* MultibodyPlant (its bodies are drawn).
        scene_graph: the SceneGraph the plant is registered with (for the shapes), or None to log
            the body poses only.
        path: the .rrd file to write (``mode="file"``); its parent folder is created.
        mode: ``"file"`` (write ``path``) or ``"viewer"`` (stream to a viewer: spawn one, or
            connect to ``viewer_url`` when given).
        period: the publish period [s], > 0 (default 1/60 s, a 60 Hz display).
        extra_ports: ``{name: size}`` or ``{name: [component names]}``: extra vector input
            ports logged as the series ``series/<name>``.
        app_id: the rerun application id.
        viewer_url: the gRPC url of a running viewer (``mode="viewer"`` only).

    Raises:
        ConfigError: an unfinalized plant, a bad mode/period/path, an extra port named like a
            built-in port, with an invalid name, or a size < 1.
        NonFiniteInputError: (at publish) a non-finite ``state``.
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        scene_graph: SceneGraph | None,
        *,
        path: str | Path | None = None,
        mode: str = "file",
        period: float = 1.0 / 60.0,
        extra_ports: Mapping[str, int | Sequence[str]] | None = None,
        app_id: str = "primo",
        viewer_url: str | None = None,
    ):
        super().__init__()
        if not plant.is_finalized():
            raise ConfigError("RerunLogger needs a finalized plant", key="plant")
        if mode not in ("file", "viewer"):
            raise ConfigError(
                f"mode must be 'file' or 'viewer', got {mode!r}", key="mode", value=mode
            )
        period = float(period)
        if not np.isfinite(period) or period <= 0.0:
            raise ConfigError(f"period must be > 0 [s], got {period}", key="period", value=period)
        if mode == "file" and path is None:
            raise ConfigError("mode='file' needs a path for the .rrd file", key="path")
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        self._period = period  # [s]
        self._path = Path(path) if path is not None else None
        self._closed = False

        self._state = self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self._torque = self.DeclareVectorInputPort("torque", plant.num_actuated_dofs())
        self._extra: dict[str, tuple] = {}
        extra_names: dict[str, list[str]] = {}
        for name, spec in (extra_ports or {}).items():
            if name in _RESERVED_PORTS or not re.fullmatch(r"[A-Za-z0-9_\-]+", str(name)):
                raise ConfigError(
                    f"extra port name {name!r} must match [A-Za-z0-9_-]+ and not be one of "
                    f"{_RESERVED_PORTS}",
                    key="extra_ports",
                    value=name,
                )
            if isinstance(spec, (int, np.integer)):
                size, components = int(spec), [f"{name}[{i}]" for i in range(int(spec))]
            else:
                components = [str(c) for c in spec]
                size = len(components)
            if size < 1:
                raise ConfigError(
                    f"extra port {name!r} needs a size >= 1, got {spec!r}",
                    key="extra_ports",
                    value=spec,
                )
            self._extra[name] = (self.DeclareVectorInputPort(name, size), f"series/{name}")
            extra_names[name] = components

        self._stream = rr.RecordingStream(app_id)
        # Only the simulated time indexes the data, so that equal runs give equal recordings.
        self._stream.set_log_time_enabled(False)
        self._stream.set_log_tick_enabled(False)
        if mode == "file":
            self._path.parent.mkdir(parents=True, exist_ok=True)
            self._stream.save(self._path)
        elif viewer_url is not None:
            self._stream.connect_grpc(viewer_url)
        else:
            rr.spawn(executable_path=str(find_rerun_viewer()), recording=self._stream)

        self._bodies = self._collect_bodies()
        self._log_static(scene_graph, extra_names)
        self.DeclarePeriodicPublishEvent(period_sec=period, offset_sec=0.0, publish=self._publish)
        self.DeclareForcedPublishEvent(self._publish)

    # ---- accessors -------------------------------------------------------------------------

    @property
    def period(self) -> float:
        """The publish period [s]."""
        return self._period

    @property
    def path(self) -> Path | None:
        """The .rrd file written (None in viewer mode)."""
        return self._path

    @property
    def recording(self) -> rr.RecordingStream:
        """The logger's own rerun recording stream."""
        return self._stream

    def body_entity_paths(self) -> list[str]:
        """The entity paths of the body transforms, ``world/<model instance>/<body>``."""
        return [entity for _, entity in self._bodies]

    def get_state_input_port(self):
        """Returns the ``state`` input port ([q; v] of the plant)."""
        return self._state

    def get_torque_input_port(self):
        """Returns the ``torque`` input port (the plant actuation, optional)."""
        return self._torque

    def get_extra_input_port(self, name: str):
        """Returns the extra input port ``name``."""
        return self._extra[name][0]

    # ---- construction ----------------------------------------------------------------------

    def _collect_bodies(self) -> list[tuple]:
        plant = self._plant
        bodies, used = [], set()
        for index in range(plant.num_bodies()):
            body = plant.get_body(BodyIndex(index))
            instance = _entity_part(plant.GetModelInstanceName(body.model_instance()))
            entity = f"world/{instance}/{_entity_part(body.name())}"
            while entity in used:
                entity += "_"
            used.add(entity)
            bodies.append((body, entity))
        return bodies

    def _log_static(self, scene_graph: SceneGraph | None, extra_names) -> None:
        stream, plant = self._stream, self._plant
        stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        stream.log("series/state", rr.SeriesLines(names=plant.GetStateNames(False)), static=True)
        stream.log(
            "series/torque", rr.SeriesLines(names=plant.GetActuatorNames(False)), static=True
        )
        for name, components in extra_names.items():
            stream.log(f"series/{name}", rr.SeriesLines(names=components), static=True)
        if scene_graph is None or not plant.geometry_source_is_registered():
            return
        inspector = scene_graph.model_inspector()
        for body, entity in self._bodies:
            frame_id = plant.GetBodyFrameIdIfExists(body.index())
            if frame_id is None:
                continue
            role = Role.kIllustration
            geometries = inspector.GetGeometries(frame_id, role)
            if not geometries:
                role = Role.kProximity
                geometries = inspector.GetGeometries(frame_id, role)
            used = set()
            for geometry_id in geometries:
                part = _entity_part(inspector.GetName(geometry_id))
                while part in used:
                    part += "_"
                used.add(part)
                self._log_shape(inspector, geometry_id, role, f"{entity}/{part}")

    def _log_shape(self, inspector, geometry_id, role, entity: str) -> None:
        shape = inspector.GetShape(geometry_id)
        X_BG = inspector.GetPoseInFrame(geometry_id)
        properties = (
            inspector.GetIllustrationProperties(geometry_id)
            if role == Role.kIllustration
            else inspector.GetProximityProperties(geometry_id)
        )
        rgba = _DEFAULT_RGBA
        if properties is not None and properties.HasProperty("phong", "diffuse"):
            rgba = properties.GetProperty("phong", "diffuse").rgba
        color = (np.clip(np.asarray(rgba, dtype=float), 0.0, 1.0) * 255.0).round().astype(np.uint8)
        solid = rr.components.FillMode.Solid
        scale = None
        if isinstance(shape, Box):
            archetype = rr.Boxes3D(
                half_sizes=[0.5 * np.asarray(shape.size())], colors=[color], fill_mode=solid
            )
        elif isinstance(shape, Sphere):
            r = shape.radius()
            archetype = rr.Ellipsoids3D(half_sizes=[[r, r, r]], colors=[color], fill_mode=solid)
        elif isinstance(shape, Ellipsoid):
            archetype = rr.Ellipsoids3D(
                half_sizes=[[shape.a(), shape.b(), shape.c()]], colors=[color], fill_mode=solid
            )
        elif isinstance(shape, Cylinder):
            archetype = rr.Cylinders3D(
                lengths=[shape.length()], radii=[shape.radius()], colors=[color], fill_mode=solid
            )
        elif isinstance(shape, Capsule):
            # rerun capsules run from z = 0 to z = length; Drake's are centered on G.
            archetype = rr.Capsules3D(
                lengths=[shape.length()],
                radii=[shape.radius()],
                translations=[[0.0, 0.0, -0.5 * shape.length()]],
                colors=[color],
                fill_mode=solid,
            )
        elif isinstance(shape, HalfSpace):
            archetype = rr.Boxes3D(
                half_sizes=[[_HALF_SPACE_HALF_WIDTH] * 2 + [_HALF_SPACE_HALF_THICKNESS]],
                centers=[[0.0, 0.0, -_HALF_SPACE_HALF_THICKNESS]],
                colors=[color],
                fill_mode=solid,
            )
        elif isinstance(shape, (Mesh, Convex)):
            source = shape.source()
            extension = shape.extension().lower()
            if not source.is_path() or extension not in _ASSET_EXTENSIONS:
                _LOG.warning(
                    "RerunLogger: %s mesh %r (%s) not drawn: rerun loads %s files from disk",
                    entity,
                    str(source.path()) if source.is_path() else "<in memory>",
                    extension,
                    ", ".join(_ASSET_EXTENSIONS),
                )
                return
            archetype = rr.Asset3D(path=source.path(), albedo_factor=color)
            scale = shape.scale3()
        else:
            _LOG.warning("RerunLogger: %s shape %s not drawn", entity, type(shape).__name__)
            return
        self._stream.log(entity, _transform(X_BG, scale), static=True)
        self._stream.log(entity, archetype, static=True)

    # ---- publishing ------------------------------------------------------------------------

    def _publish(self, context):
        if self._closed:
            return EventStatus.DidNothing()
        stream, plant = self._stream, self._plant
        x = np.asarray(self._state.Eval(context), dtype=float)
        if not np.all(np.isfinite(x)):
            raise NonFiniteInputError(self.get_name() or "RerunLogger", "state", x)
        stream.set_time("sim_time", duration=float(context.get_time()))
        plant.SetPositionsAndVelocities(self._plant_context, x)
        world_index = plant.world_body().index()
        for body, entity in self._bodies:
            if body.index() != world_index:
                stream.log(entity, _transform(plant.EvalBodyPoseInWorld(self._plant_context, body)))
        stream.log("series/state", rr.Scalars(x))
        if self._torque.HasValue(context) and self._torque.size() > 0:
            stream.log("series/torque", rr.Scalars(self._torque.Eval(context)))
        for port, entity in self._extra.values():
            if port.HasValue(context):
                stream.log(entity, rr.Scalars(port.Eval(context)))
        return EventStatus.Succeeded()

    def flush(self) -> None:
        """Flushes the logged data to the sink (file or viewer), blocking."""
        self._stream.flush()

    def close(self) -> None:
        """Flushes and disconnects the recording (the .rrd file is complete afterwards).

        Later publishes do nothing. Calling close twice is harmless.
        """
        if self._closed:
            return
        self._stream.flush()
        self._stream.disconnect()
        self._closed = True


def AddRerunLogger(
    builder: DiagramBuilder,
    plant: MultibodyPlant,
    scene_graph: SceneGraph | None,
    *,
    path: str | Path | None,
    extra_ports: Mapping[str, int | Sequence[str]] | None = None,
    period: float = 1.0 / 60.0,
    mode: str = "file",
    app_id: str = "primo",
    viewer_url: str | None = None,
    name: str = "rerun_logger",
) -> RerunLogger:
    """Adds a :class:`RerunLogger` to ``builder`` and connects the plant's state output to it.

    The ``torque`` and extra ports are left for the caller to connect (an unconnected torque is
    not logged; an unconnected extra port is skipped).

    Args:
        builder: the diagram builder holding ``plant`` (finalized) and ``scene_graph``.
        plant: the simulated plant.
        scene_graph: its SceneGraph (or None: poses only, no shapes).
        path: the .rrd file (``mode="file"``).
        extra_ports: extra series ports, see :class:`RerunLogger`.
        period: the publish period [s].
        mode: ``"file"`` or ``"viewer"``.
        app_id: the rerun application id.
        viewer_url: the gRPC url of a running viewer (``mode="viewer"``).
        name: the system name.

    Returns:
        The added logger.
    """
    logger = builder.AddSystem(
        RerunLogger(
            plant,
            scene_graph,
            path=path,
            mode=mode,
            period=period,
            extra_ports=extra_ports,
            app_id=app_id,
            viewer_url=viewer_url,
        )
    )
    logger.set_name(name)
    builder.Connect(plant.get_state_output_port(), logger.get_state_input_port())
    return logger
