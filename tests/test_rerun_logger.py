"""Tests of the rerun logger: a short simulation written to .rrd and read back."""

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, VectorLogSink

from primo.systems.core.errors import ConfigError
from primo.systems.recording.rerun_logger import AddRerunLogger, RerunLogger

PENDULUM_SDF = """<?xml version="1.0"?>
<sdf version="1.9">
  <model name="pendulum">
    <link name="arm">
      <pose>0 0 -0.25 0 0 0</pose>
      <inertial>
        <mass>1.0</mass>
        <inertia><ixx>0.02</ixx><iyy>0.02</iyy><izz>0.002</izz>
          <ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
      <visual name="rod">
        <geometry><box><size>0.05 0.05 0.5</size></box></geometry>
      </visual>
      <visual name="bob">
        <pose>0 0 -0.25 0 0 0</pose>
        <geometry><sphere><radius>0.08</radius></sphere></geometry>
      </visual>
    </link>
    <joint name="hinge" type="revolute">
      <parent>world</parent>
      <child>arm</child>
      <pose>0 0 0.25 0 0 0</pose>
      <axis><xyz>0 1 0</xyz><limit><effort>10</effort></limit></axis>
    </joint>
  </model>
</sdf>
"""
PERIOD = 0.05  # [s]
T_FINAL = 0.5  # [s]
TAU = 0.3  # [N·m]


def _build(path, extra_ports=None):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    Parser(plant).AddModelsFromString(PENDULUM_SDF, "sdf")
    plant.Finalize()
    plant.SetDefaultPositions([0.6])
    logger = AddRerunLogger(
        builder, plant, scene_graph, path=path, period=PERIOD, extra_ports=extra_ports
    )
    torque = builder.AddSystem(ConstantVectorSource([TAU]))
    builder.Connect(torque.get_output_port(), plant.get_actuation_input_port())
    builder.Connect(torque.get_output_port(), logger.get_torque_input_port())
    state_log = builder.AddSystem(
        VectorLogSink(plant.num_multibody_states(), publish_period=PERIOD)
    )
    builder.Connect(plant.get_state_output_port(), state_log.get_input_port())
    return builder, plant, logger, state_log


def _read(path):
    """Maps each entity path to its (static chunks, temporal record batches)."""
    entities = {}
    for chunk in rr.chunk.RrdReader(path).stream().to_chunks():
        static, temporal = entities.setdefault(chunk.entity_path, ([], []))
        (static if chunk.is_static else temporal).append(chunk.to_record_batch())
    return entities


def _column(batches, name):
    """Concatenates a column over record batches, sorted by sim_time; returns (times, values)."""
    table = pa.Table.from_batches(batches)
    times = table.column("sim_time").cast(pa.int64()).to_numpy() * 1e-9  # [s]
    values = table.column(name).to_pylist()
    order = np.argsort(times)
    return times[order], [values[i] for i in order]


def test_rerun_logger_writes_poses_shapes_and_series(tmp_path):
    """The .rrd holds the shapes, X_WB per publish matching the plant, and every series."""
    path = tmp_path / "run.rrd"
    builder, plant, logger, state_log = _build(path, extra_ports={"task_error": ["x", "y", "z"]})
    error = builder.AddSystem(ConstantVectorSource([1.0, -2.0, 3.0]))
    builder.Connect(error.get_output_port(), logger.get_extra_input_port("task_error"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(T_FINAL)
    logger.close()
    assert path.stat().st_size > 1000

    entities = _read(path)
    expected_times = np.arange(0.0, T_FINAL + 1e-9, PERIOD)  # publishes at 0, 0.05, ..., 0.5 s
    # Shapes: static, one per visual, in the body's entity subtree with their type.
    rod = entities["/world/pendulum/arm/pendulum__rod"][0]
    bob = entities["/world/pendulum/arm/pendulum__bob"][0]
    rod_names = {field.name for batch in rod for field in batch.schema}
    bob_names = {field.name for batch in bob for field in batch.schema}
    assert "Boxes3D:half_sizes" in rod_names and "Ellipsoids3D:half_sizes" in bob_names
    assert "Transform3D:translation" in bob_names
    half_sizes = pa.Table.from_batches([b for b in rod if "Boxes3D:half_sizes" in b.schema.names])
    assert np.allclose(
        half_sizes.column("Boxes3D:half_sizes").to_pylist()[0][0], [0.025, 0.025, 0.25]
    )

    # Body poses: one per publish, equal to the plant's X_WB at the logged states.
    times, translations = _column(entities["/world/pendulum/arm"][1], "Transform3D:translation")
    _, rotations = _column(entities["/world/pendulum/arm"][1], "Transform3D:mat3x3")
    assert np.allclose(times, expected_times, atol=1e-9)
    states = state_log.FindLog(simulator.get_context()).data().T
    assert states.shape[0] == expected_times.size
    context = plant.CreateDefaultContext()
    body = plant.GetBodyByName("arm")
    for x, p, R in zip(states, translations, rotations):
        plant.SetPositionsAndVelocities(context, x)
        X_WB = plant.EvalBodyPoseInWorld(context, body)
        assert np.allclose(p[0], X_WB.translation(), atol=1e-6)
        # rerun stores mat3x3 column-major.
        assert np.allclose(np.reshape(R[0], (3, 3), order="F"), X_WB.rotation().matrix(), atol=1e-6)
    # The pendulum moved (the recording shows a motion).
    assert abs(states[-1, 0] - states[0, 0]) > 0.05

    # Series: state, torque and the extra port at every publish, with component names.
    state_times, state_values = _column(entities["/series/state"][1], "Scalars:scalars")
    assert np.allclose(state_times, expected_times, atol=1e-9)
    assert np.allclose(np.array(state_values), states, atol=1e-6)
    torque_times, torque_values = _column(entities["/series/torque"][1], "Scalars:scalars")
    assert torque_times.size == expected_times.size and np.allclose(torque_values, TAU)
    error_times, error_values = _column(entities["/series/task_error"][1], "Scalars:scalars")
    assert error_times.size == expected_times.size
    assert np.allclose(np.array(error_values), [1.0, -2.0, 3.0])
    names = pa.Table.from_batches(entities["/series/task_error"][0]).column("SeriesLines:names")
    assert names.to_pylist()[0] == ["x", "y", "z"]


def test_rerun_logger_skips_unconnected_torque(tmp_path):
    """An unconnected torque port is not logged; two loggers do not share a recording."""
    paths = [tmp_path / "a.rrd", tmp_path / "b.rrd"]
    loggers, simulators = [], []
    for path in paths:
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        Parser(plant).AddModelsFromString(PENDULUM_SDF, "sdf")
        plant.Finalize()
        loggers.append(AddRerunLogger(builder, plant, scene_graph, path=path, period=PERIOD))
        zero = builder.AddSystem(ConstantVectorSource([0.0]))
        builder.Connect(zero.get_output_port(), plant.get_actuation_input_port())
        simulators.append(Simulator(builder.Build()))
    simulators[0].AdvanceTo(0.1)
    simulators[1].AdvanceTo(0.2)
    for logger in loggers:
        logger.close()
    counts = []
    for path in paths:
        entities = _read(path)
        assert "/series/torque" not in entities or not entities["/series/torque"][1]
        times, _ = _column(entities["/world/pendulum/arm"][1], "Transform3D:translation")
        counts.append(times.size)
    assert counts == [3, 5]


def test_rerun_logger_bad_configuration_raises(tmp_path):
    """An unfinalized plant, bad mode/period, or a reserved extra port name raise ConfigError."""
    plant = MultibodyPlant(0.0)
    with pytest.raises(ConfigError):
        RerunLogger(plant, None, path=tmp_path / "x.rrd")
    plant.Finalize()
    with pytest.raises(ConfigError):
        RerunLogger(plant, None, path=tmp_path / "x.rrd", mode="tcp")
    with pytest.raises(ConfigError):
        RerunLogger(plant, None, path=tmp_path / "x.rrd", period=0.0)
    with pytest.raises(ConfigError):
        RerunLogger(plant, None, path=tmp_path / "x.rrd", extra_ports={"state": 2})
    with pytest.raises(ConfigError):
        RerunLogger(plant, None, path=None)


SHAPES_SDF = """<?xml version="1.0"?>
<sdf version="1.9">
  <model name="shapes">
    <link name="base">
      <inertial><mass>1.0</mass>
        <inertia><ixx>0.01</ixx><iyy>0.01</iyy><izz>0.01</izz>
          <ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
      <visual name="can"><geometry><cylinder><radius>0.1</radius><length>0.3</length></cylinder>
      </geometry></visual>
      <visual name="pill"><geometry><capsule><radius>0.05</radius><length>0.2</length></capsule>
      </geometry></visual>
      <visual name="tetra"><geometry><mesh><uri>{mesh}</uri><scale>2 2 2</scale></mesh>
      </geometry></visual>
    </link>
    <link name="tip">
      <pose>0 0 0.5 0 0 0</pose>
      <inertial><mass>0.1</mass>
        <inertia><ixx>0.001</ixx><iyy>0.001</iyy><izz>0.001</izz>
          <ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
      <collision name="contact"><geometry><sphere><radius>0.03</radius></sphere></geometry>
      </collision>
    </link>
    <joint name="weld" type="fixed"><parent>base</parent><child>tip</child></joint>
  </model>
</sdf>
"""
TETRAHEDRON_OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"


def test_rerun_logger_draws_every_shape_type(tmp_path):
    """Cylinder, capsule and .obj mesh visuals are drawn; a collision-only body falls back."""
    mesh = tmp_path / "tetra.obj"
    mesh.write_text(TETRAHEDRON_OBJ)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    Parser(plant).AddModelsFromString(SHAPES_SDF.format(mesh=mesh.as_uri()), "sdf")
    plant.Finalize()
    path = tmp_path / "shapes.rrd"
    logger = AddRerunLogger(builder, plant, scene_graph, path=path, period=PERIOD)
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(0.1)
    logger.close()
    entities = _read(path)

    def static_fields(entity):
        return {field.name for batch in entities[entity][0] for field in batch.schema}

    assert "Cylinders3D:lengths" in static_fields("/world/shapes/base/shapes__can")
    assert "Capsules3D:lengths" in static_fields("/world/shapes/base/shapes__pill")
    tetra = static_fields("/world/shapes/base/shapes__tetra")
    assert "Asset3D:blob" in tetra and "Transform3D:scale" in tetra
    assert "Ellipsoids3D:half_sizes" in static_fields("/world/shapes/tip/shapes__contact")
    # The free base falls under gravity; the welded tip follows it 0.5 m above.
    _, base = _column(entities["/world/shapes/base"][1], "Transform3D:translation")
    _, tip = _column(entities["/world/shapes/tip"][1], "Transform3D:translation")
    assert len(base) == 3 and base[-1][0][2] < base[0][0][2] - 0.01
    assert np.allclose(np.array(tip)[:, 0] - np.array(base)[:, 0], [0.0, 0.0, 0.5], atol=1e-6)


def test_viewer_is_found_next_to_python_when_not_on_path(monkeypatch, tmp_path):
    """With an empty PATH the venv's own bin/rerun is used; with none anywhere: ConfigError."""
    import sys
    from pathlib import Path

    from primo.systems.core.errors import ConfigError
    from primo.systems.recording.rerun_logger import find_rerun_viewer

    monkeypatch.setenv("PATH", "")
    beside = Path(sys.executable).parent / "rerun"
    if beside.exists():  # rerun-sdk installs its viewer launcher into the venv's bin/
        assert find_rerun_viewer() == beside
    monkeypatch.setattr(sys, "executable", str(tmp_path / "python"))
    with pytest.raises(ConfigError, match="logger.rerun_mode=viewer: no rerun viewer"):
        find_rerun_viewer()
