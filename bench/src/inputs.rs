//! The rig's input files as the commands load them: each either from a given path or
//! the embedded default, so every command reads them the same way and names the
//! embedded ones the same way in errors.

use std::path::Path;
use std::time::Duration;

use anyhow::{Result, bail};
use rt_plant::Maneuver;
use rt_plant::maneuver::BUILT_IN;
use rt_plant::params::VehicleParams;
use rt_plant::plant_loop::{DEFAULT_MAP_TOML, PlantIo, map};

/// The default rig network, embedded.
pub(crate) const RIG_DBC: &str = include_str!("../../deploy/rig/bench.dbc");
/// How errors name the embedded rig network.
pub(crate) const RIG_DBC_NAME: &str = "<embedded deploy/rig/bench.dbc>";

/// The network DBC at `path`, or the embedded rig DBC; with the name errors use.
pub(crate) fn load_dbc(path: Option<&Path>) -> Result<(dbc::Dbc, String)> {
    Ok(match path {
        Some(p) => (dbc::load(p)?.dbc, p.display().to_string()),
        None => (
            dbc::parse(RIG_DBC, RIG_DBC_NAME)?.dbc,
            RIG_DBC_NAME.to_string(),
        ),
    })
}

/// The plant's signal mapping at `path`, or the embedded deploy/rig/plant-map.toml,
/// compiled against `dbc` for a loop of `period`.
pub(crate) fn load_plant_map(
    path: Option<&Path>,
    dbc: &dbc::Dbc,
    period: Duration,
) -> Result<PlantIo> {
    Ok(match path {
        Some(p) => map::load(p, dbc, period)?,
        None => map::compile(
            DEFAULT_MAP_TOML,
            "<embedded deploy/rig/plant-map.toml>",
            dbc,
            period,
        )?,
    })
}

/// The vehicle parameters at `path`, or the embedded BMW 320i.
pub(crate) fn load_vehicle(path: Option<&Path>) -> Result<VehicleParams> {
    Ok(match path {
        Some(p) => VehicleParams::from_file(p)?,
        None => VehicleParams::default(),
    })
}

/// A maneuver file, or a built-in maneuver's name; `None`: the ISO 7401 step steer.
pub(crate) fn load_maneuver(arg: Option<&str>) -> Result<Maneuver> {
    let Some(arg) = arg else {
        return Ok(Maneuver::default_step_steer());
    };
    let path = Path::new(arg);
    if !path.exists() {
        if let Some(m) = Maneuver::built_in(arg) {
            return Ok(m);
        }
        let names: Vec<&str> = BUILT_IN.iter().map(|(n, _)| *n).collect();
        bail!(
            "{arg}: no such file and no built-in maneuver of that name (built-ins: {})",
            names.join(", ")
        );
    }
    Ok(Maneuver::from_file(path)?)
}
