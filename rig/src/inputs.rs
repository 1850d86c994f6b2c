//! The rig's input files as every command loads them: each either from a given path or
//! the embedded default, so every command reads them the same way and names the
//! embedded ones the same way in errors.

use std::path::Path;
use std::time::Duration;

use rt_plant::Maneuver;
use rt_plant::ecu::sensors::SensorParams;
use rt_plant::ecu::{AbsParams, VdcParams};
use rt_plant::maneuver::BUILT_IN;
use rt_plant::params::VehicleParams;
use rt_plant::plant_loop::{DEFAULT_MAP_TOML, PlantIo, map};

use crate::error::{Result, RigError};

/// The default rig network, embedded (`deploy/rig/bench.dbc`).
pub use rt_plant::ecu::wire::RIG_DBC;
/// How errors name the embedded rig network.
pub const RIG_DBC_NAME: &str = "<embedded deploy/rig/bench.dbc>";
/// How errors name the embedded plant mapping.
pub const PLANT_MAP_NAME: &str = "<embedded deploy/rig/plant-map.toml>";

/// The network DBC at `path`, or the embedded rig DBC; with the name errors use.
pub fn load_dbc(path: Option<&Path>) -> Result<(dbc::Dbc, String)> {
    Ok(match path {
        Some(p) => (dbc::load(p)?.dbc, p.display().to_string()),
        None => (
            dbc::parse(RIG_DBC, RIG_DBC_NAME)?.dbc,
            RIG_DBC_NAME.to_string(),
        ),
    })
}

/// The embedded rig DBC.
pub fn rig_dbc() -> dbc::Dbc {
    load_dbc(None)
        .map(|(d, _)| d)
        .unwrap_or_else(|e| unreachable!("the embedded rig DBC parses: {e}"))
}

/// The plant's signal mapping at `path`, or the embedded deploy/rig/plant-map.toml,
/// compiled against `dbc` for a loop of `period`.
pub fn load_plant_map(path: Option<&Path>, dbc: &dbc::Dbc, period: Duration) -> Result<PlantIo> {
    Ok(match path {
        Some(p) => map::load(p, dbc, period)?,
        None => map::compile(DEFAULT_MAP_TOML, PLANT_MAP_NAME, dbc, period)?,
    })
}

/// The vehicle parameters at `path`, or the embedded BMW 320i.
pub fn load_vehicle(path: Option<&Path>) -> Result<VehicleParams> {
    Ok(match path {
        Some(p) => VehicleParams::from_file(p)?,
        None => VehicleParams::default(),
    })
}

/// The VDC calibration at `path`, or the embedded one.
pub fn load_vdc(path: Option<&Path>) -> Result<VdcParams> {
    Ok(match path {
        Some(p) => VdcParams::from_file(p)?,
        None => VdcParams::default(),
    })
}

/// The ABS calibration at `path`, or the embedded one.
pub fn load_abs(path: Option<&Path>) -> Result<AbsParams> {
    Ok(match path {
        Some(p) => AbsParams::from_file(p)?,
        None => AbsParams::default(),
    })
}

/// The sensor models at `path`, or none (perfect sensors).
pub fn load_sensors(path: Option<&Path>) -> Result<Option<SensorParams>> {
    path.map(SensorParams::from_file)
        .transpose()
        .map_err(RigError::from)
}

/// A maneuver file, or a built-in maneuver's name; `None`: the ISO 7401 step steer.
pub fn load_maneuver(arg: Option<&str>) -> Result<Maneuver> {
    let Some(arg) = arg else {
        return Ok(Maneuver::default_step_steer());
    };
    let path = Path::new(arg);
    if !path.exists() {
        if let Some(m) = Maneuver::built_in(arg) {
            return Ok(m);
        }
        return Err(RigError::Invalid(format!(
            "{arg}: no such file and no built-in maneuver of that name (built-ins: {})",
            built_in_names()
        )));
    }
    Ok(Maneuver::from_file(path)?)
}

/// The built-in maneuvers' names, comma separated.
pub fn built_in_names() -> String {
    BUILT_IN
        .iter()
        .map(|(n, _)| *n)
        .collect::<Vec<_>>()
        .join(", ")
}

/// A fault script file parsed against `dbc`; errors name the file.
pub fn load_script(path: &Path, dbc: &dbc::Dbc) -> Result<fault_scripts::Script> {
    let text = std::fs::read_to_string(path).map_err(|e| RigError::read(path, e))?;
    fault_scripts::parse(&text, Some(dbc))
        .map_err(|e| RigError::Script(e.in_file(path.display().to_string())))
}
