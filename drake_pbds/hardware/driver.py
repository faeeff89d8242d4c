"""The iiwa's LCM conventions and the scenario's ``iiwa_driver`` config,
read with the scenario (:func:`load`) and checked for this controller
(:func:`drake_pbds.scenario.validation.check_driver`)."""

from __future__ import annotations

from pydrake.lcm import DrakeLcm
from pydrake.manipulation import IiwaDriver

from drake_pbds.scenario.config import ScenarioConfig
from drake_pbds.scenario.reading import read
from drake_pbds.scenario.validation import check_driver

# the channels Drake's BuildIiwaControl and the robot's driver use
STATUS_CHANNEL, COMMAND_CHANNEL = "IIWA_STATUS", "IIWA_COMMAND"
DEFAULT_LCM_URL = DrakeLcm().get_lcm_url()  # LCM's own default: this machine only (ttl=0)
WATCHDOG_STATUS_PERIODS = 3  # the watchdog's timeout, in lcm_status_period


def load(path) -> tuple[ScenarioConfig, IiwaDriver]:
    """The scenario file and its ``iiwa_driver``; ConfigError names the key."""
    config = read(path)
    return config, driver_config(config, str(path))


def driver_config(config: ScenarioConfig, file: str = "<config>") -> IiwaDriver:
    """The scenario's IiwaDriver (unset: torque_only with Drake's defaults),
    checked for what this controller needs."""
    return check_driver(config, file, WATCHDOG_STATUS_PERIODS)


def watchdog_timeout(driver: IiwaDriver) -> float:
    return WATCHDOG_STATUS_PERIODS * driver.lcm_status_period
