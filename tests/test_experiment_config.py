"""The experiment config: the shipped campaigns/poseidyn.yaml is the default, bad input is one ConfigError line."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from capdet_mc.config import ConfigError
from capdet_mc.experiment.config import ExperimentConfig, experiment_from_dict, load_experiment

SHIPPED = Path(__file__).resolve().parents[1] / "campaigns" / "poseidyn.yaml"


def test_shipped_yaml_is_the_default() -> None:
    assert load_experiment(SHIPPED) == ExperimentConfig()
    assert load_experiment(None) == ExperimentConfig()


def test_defaults_are_tables_2_and_3() -> None:
    c = ExperimentConfig()
    assert c.chaser.base_position == (3.3, 3.3) and c.target.position == (1.0, 1.3)
    assert c.chaser.initial_joints_deg == [-80.0, -80.0, 0.0] and c.chaser.grasp_joints_deg == [-60.0, 60.0, 0.0]
    assert (c.guidance.t_f, c.guidance.replan_period) == (70.0, 10.0)
    assert c.guidance.max_preset == 7.0  # Table 3's 10 s carries joint 2 to its limit at t_ps (see the config)
    assert (c.guidance.nodes_step1, c.guidance.nodes_step2, c.guidance.eps_step1, c.guidance.eps_step2) == (26, 20, 0.1, 0.1)
    assert (c.target.rate_deg_s, c.target.initial_attitude_deg) == (5.0, -100.0)
    assert c.capture.gripper_threshold == 0.05 and c.capture.deceleration_s == 5.0 and c.capture.engage == "planned_time"
    assert c.tracking.rate_hz == 50.0 and c.chaser.thrusters.force == 0.15
    assert c.table.residual_acceleration == 1.871e-4 and c.table.residual_angular_acceleration_deg_s2 == 7.56e-2


@pytest.mark.parametrize(
    ("patch", "field"),
    [
        ({"tracking": {"rate_hz": 0}}, "tracking.rate_hz"),
        ({"target": {"rate_deg_s": -5}}, "target.rate_deg_s"),
        ({"guidance": {"replan_period": 0}}, "guidance.replan_period"),
        ({"capture": {"gripper_threshold": 0}}, "capture.gripper_threshold"),
        ({"capture": {"gripper_threshold": -0.01}}, "capture.gripper_threshold"),
        ({"chaser": {"wheel": {"inertia": 1e-3, "colour": "red"}}}, "chaser.wheel.colour"),
        ({"targett": {}}, "targett"),
        ({"navigation": {"encoder_resolution_arcsec": [150, 0, 317]}}, "navigation.encoder_resolution_arcsec"),
    ],
)
def test_bad_input_is_one_line_naming_file_and_field(tmp_path: Path, patch: dict, field: str) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(patch))
    with pytest.raises(ConfigError) as e:
        load_experiment(p)
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg and f"'{field}'" in msg


def test_not_a_mapping_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="mapping"):
        experiment_from_dict([1, 2], "x.yaml")
    with pytest.raises(ConfigError, match="no such file"):
        load_experiment(tmp_path / "nope.yaml")


def test_config_that_does_not_fit_the_urdf_or_a_bad_maneuver_is_refused_before_any_run(tmp_path: Path) -> None:
    from capdet_mc.experiment.run import run_experiment

    with pytest.raises(ConfigError, match="'chaser.initial_joints_deg'"):
        run_experiment(ExperimentConfig(chaser={"initial_joints_deg": [0.0, 0.0]}), 1, 0, tmp_path)
    with pytest.raises(ConfigError, match="'navigation.encoder_resolution_arcsec'"):
        run_experiment(ExperimentConfig(navigation={"encoder_resolution_arcsec": [150.0]}), 1, 0, tmp_path)
    with pytest.raises(ConfigError, match="--maneuver"):
        run_experiment(None, 1, 0, tmp_path, "capture_everything")
    assert not any(tmp_path.iterdir())
