"""Fleets: many robots, each re-measured campaign after campaign; which ones drift.

A fleet folder is ``FLEET/<robot id>/<campaign>/``, each campaign a dataset folder
(:mod:`~kalibrot_pin.fleet.layout`: :func:`read_fleet`, :func:`check_fleet`).

* :func:`calibrate_fleet` calibrates every campaign as ``kalibrot-pin calibrate
  --dataset`` would, each as one transaction in ``RESULTS/<robot>/<campaign>/``, on local
  processes (Dask's local cluster, or a process pool without Dask) or on a Dask cluster;
  it skips campaigns whose inputs did not change and writes ``RESULTS/fleet.json``
  (``kalibrot-pin/fleet@1``) (:mod:`~kalibrot_pin.fleet.run`,
  :mod:`~kalibrot_pin.fleet.campaign`);
* :func:`fleet_drift` compares each robot's calibrations campaign to campaign: the joint
  origins and zero offsets (with their std), the predicted tip over fixed reference
  configurations, and one chi-square test over the robot's identifiable parameters at a
  stated false-alarm rate (:mod:`~kalibrot_pin.fleet.drift`); :func:`write_drift_page`
  shows it on one HTML page (:mod:`~kalibrot_pin.fleet.page`);
* :func:`simulate_fleet` writes a simulated fleet, with corrupted campaigns and drifts
  if asked (:mod:`~kalibrot_pin.fleet.simulate`).

Dask (the ``fleet`` extra: ``pip install -e '.[fleet]'``) is imported only when a run uses it.
"""

from __future__ import annotations

from kalibrot_pin.fleet._engines import (
    ENGINES,
    INSTALL_HINT,
    dask_available,
    default_workers,
)
from kalibrot_pin.fleet.campaign import (
    CAMPAIGN_FILE,
    CAMPAIGN_FORMAT,
    CAMPAIGN_STATUSES,
    LOG_FILE,
    RESULT_FILE,
    URDF_FILE,
    CampaignJob,
    CampaignRecord,
    calibrate_arguments,
    calibrate_command,
    held_out_figures,
    input_hash,
    read_record,
    run_campaign,
)
from kalibrot_pin.fleet.drift import (
    DRIFT_FORMAT,
    FALSE_ALARM,
    REFERENCE_CONFIGURATIONS,
    CalibratedCampaign,
    CampaignChange,
    FleetDrift,
    JointChange,
    ParameterTest,
    RobotDrift,
    TipChange,
    compare_campaigns,
    fleet_drift,
    format_drift,
    load_campaign,
    parameter_test,
    reference_configurations,
    tip_change,
)
from kalibrot_pin.fleet.layout import Campaign, CampaignCheck, Fleet, check_fleet, read_fleet
from kalibrot_pin.fleet.page import drift_page, write_drift_page
from kalibrot_pin.fleet.run import (
    FLEET_FORMAT,
    SUMMARY_FILE,
    FleetProgress,
    FleetRun,
    calibrate_fleet,
    plan_fleet,
    read_summary,
)
from kalibrot_pin.fleet.simulate import (
    CORRUPTIONS,
    SIMULATION_FILE,
    FleetSimulation,
    SimulatedDrift,
    read_simulation,
    simulate_fleet,
)

__all__ = [
    "CAMPAIGN_FILE",
    "CAMPAIGN_FORMAT",
    "CORRUPTIONS",
    "DRIFT_FORMAT",
    "ENGINES",
    "FALSE_ALARM",
    "FLEET_FORMAT",
    "INSTALL_HINT",
    "LOG_FILE",
    "REFERENCE_CONFIGURATIONS",
    "RESULT_FILE",
    "SIMULATION_FILE",
    "CAMPAIGN_STATUSES",
    "SUMMARY_FILE",
    "URDF_FILE",
    "CalibratedCampaign",
    "Campaign",
    "CampaignChange",
    "CampaignCheck",
    "CampaignJob",
    "CampaignRecord",
    "Fleet",
    "FleetDrift",
    "FleetProgress",
    "FleetRun",
    "FleetSimulation",
    "JointChange",
    "ParameterTest",
    "RobotDrift",
    "SimulatedDrift",
    "TipChange",
    "calibrate_arguments",
    "calibrate_command",
    "calibrate_fleet",
    "check_fleet",
    "compare_campaigns",
    "dask_available",
    "default_workers",
    "drift_page",
    "fleet_drift",
    "format_drift",
    "held_out_figures",
    "input_hash",
    "load_campaign",
    "parameter_test",
    "plan_fleet",
    "read_fleet",
    "read_record",
    "read_simulation",
    "read_summary",
    "reference_configurations",
    "run_campaign",
    "simulate_fleet",
    "tip_change",
    "write_drift_page",
]
