//! The daemon's one TOML configuration file: its sections (camera, recipe, pipeline, output,
//! serial, calibration, map, logging, http), loading with the failing key's path, and range checks.
//!
//! Each section's type lives in the module that uses it; this module only assembles them, so
//! adding a key means touching one module and `config/honeycombd.toml`, nothing else.

use crate::validate::Invalid;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Where the service looks for its config when `--config` is not given.
pub const DEFAULT_PATH: &str = "/etc/honeycombd/honeycombd.toml";

/// The whole configuration. Every section and key has a default, so an empty file is valid.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub camera: crate::source::camera::CameraConfig,
    pub recipe: crate::recipe::RecipeConfig,
    pub pipeline: crate::daemon::pipeline::PipelineConfig,
    pub output: crate::sink::OutputConfig,
    pub serial: crate::link::SerialConfig,
    pub calibration: crate::calib::CalibrationConfig,
    pub map: crate::map::MapConfig,
    pub logging: crate::daemon::logging::LoggingConfig,
    pub http: crate::view::HttpConfig,
}

impl Config {
    /// Reads, parses and validates a config file. The error is one line naming the file, the
    /// key path and the reason.
    pub fn load(path: &Path) -> anyhow::Result<Config> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| crate::input_error(format!("{}: cannot read: {e}", path.display())))?;
        Config::parse(&text).map_err(|msg| crate::input_error(format!("{}: {msg}", path.display())))
    }

    /// Loads `path` when given, else the default path when it exists, else the defaults.
    pub fn load_or_default(path: Option<&PathBuf>) -> anyhow::Result<Config> {
        match path {
            Some(p) => Config::load(p),
            None if Path::new(DEFAULT_PATH).exists() => Config::load(Path::new(DEFAULT_PATH)),
            None => Ok(Config::default()),
        }
    }

    /// Parses and validates config text; the error names the key path and the reason, and
    /// for a number its key's type cannot hold (`workers = -1`) the range the key allows.
    pub fn parse(text: &str) -> Result<Config, String> {
        let deserializer = toml::Deserializer::new(text);
        let mut config: Config = serde_path_to_error::deserialize(deserializer).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            let reason = inner.message().to_string();
            let line = inner
                .span()
                .map(|s| format!(" (line {})", text[..s.start].lines().count().max(1)))
                .unwrap_or_default();
            if path == "." || path.is_empty() {
                return format!("{reason}{line}");
            }
            let allowed = if reason.starts_with("invalid value: integer") {
                allowed_range(text, &path)
                    .map(|range| format!("; allowed: {range}"))
                    .unwrap_or_default()
            } else {
                String::new()
            };
            format!("key `{path}`: {reason}{line}{allowed}")
        })?;
        config.validate().map_err(|i| i.to_string())?;
        // The recipe finds a tall block's top edges on the side of its bands away from where
        // the calibrated camera sees the table's normal vanish.
        config.recipe.graph.vanishing_point = config.calibration.vertical_vanishing_point();
        Ok(config)
    }

    /// The pixel → mm mapping of the `[calibration]` section, to share between the sinks and
    /// the link (one copy, so a block height set at run time reaches all of them).
    pub fn mapping(&self) -> anyhow::Result<crate::calib::SharedMapping> {
        crate::calib::Mapping::new(&self.calibration)
            .map(crate::calib::SharedMapping::new)
            .map_err(|i| crate::input_error(i.within("calibration").to_string()))
    }

    /// Range and consistency checks of every section.
    pub fn validate(&self) -> Result<(), Invalid> {
        fn within(section: &str, r: Result<(), Invalid>) -> Result<(), Invalid> {
            r.map_err(|i| i.within(section))
        }
        within("camera", self.camera.validate())?;
        within("recipe", self.recipe.validate())?;
        within("pipeline", self.pipeline.validate())?;
        within("output", self.output.validate())?;
        within("serial", self.serial.validate())?;
        within("calibration", self.calibration.validate())?;
        within("map", self.map.validate())?;
        within("logging", self.logging.validate())?;
        within("http", self.http.validate())?;
        Ok(())
    }
}

/// The range the integer key at `path` allows, as its own range check states it: the config
/// is validated again with the largest value the key's type holds in its place (the check
/// lives with the section's owner, so it is asked rather than repeated here).
fn allowed_range(text: &str, path: &str) -> Option<String> {
    let mut doc: toml::Table = toml::from_str(text).ok()?;
    for big in [i64::MAX, u32::MAX.into(), u16::MAX.into(), u8::MAX.into()] {
        let (parents, key) = path.rsplit_once('.').unwrap_or(("", path));
        let mut table = &mut doc;
        for part in parents.split('.').filter(|p| !p.is_empty()) {
            table = table.get_mut(part)?.as_table_mut()?;
        }
        table.insert(key.to_string(), toml::Value::Integer(big));
        let probe = toml::to_string(&doc).ok()?;
        let Some(config) = toml::from_str::<Config>(&probe).ok() else {
            continue;
        };
        let invalid = config.validate().err()?;
        return (invalid.key == path)
            .then(|| {
                invalid
                    .reason
                    .split_once("out of range ")
                    .map(|(_, r)| r.to_string())
            })
            .flatten();
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_gives_defaults() {
        let c = Config::parse("").unwrap();
        assert_eq!(c.pipeline.workers, Config::default().pipeline.workers);
    }

    #[test]
    fn unknown_key_is_named_with_its_path() {
        let err = Config::parse("[pipeline]\nworkerz = 3\n").unwrap_err();
        assert!(err.contains("workerz"), "{err}");
        assert!(err.contains("pipeline"), "{err}");
    }

    #[test]
    fn a_number_its_type_cannot_hold_names_the_allowed_range() {
        let err = Config::parse("[pipeline]\nworkers = -1\n").unwrap_err();
        assert!(
            err.contains("pipeline.workers") && err.ends_with("allowed: 0..=256"),
            "{err}"
        );
        let err = Config::parse("[serial]\nbaud = -5\n").unwrap_err();
        assert!(err.ends_with("allowed: 50..=12000000"), "{err}");
    }

    #[test]
    fn wrong_type_is_named_with_its_path() {
        let err = Config::parse("[pipeline]\nworkers = \"many\"\n").unwrap_err();
        assert!(err.contains("pipeline.workers"), "{err}");
    }

    /// The dotted paths of every float key in `value`, with its place in an array if any.
    fn float_keys(value: &toml::Value, path: &str, out: &mut Vec<(String, Option<usize>)>) {
        match value {
            toml::Value::Float(_) => out.push((path.to_string(), None)),
            toml::Value::Array(items) if items.iter().all(|v| v.is_float()) => {
                out.extend((0..items.len()).map(|i| (path.to_string(), Some(i))));
            }
            toml::Value::Table(table) => {
                for (key, v) in table {
                    let path = if path.is_empty() {
                        key.clone()
                    } else {
                        format!("{path}.{key}")
                    };
                    float_keys(v, &path, out);
                }
            }
            _ => {}
        }
    }

    #[test]
    fn every_float_key_refuses_values_that_are_not_finite_numbers() {
        let defaults = toml::Value::try_from(Config::default()).unwrap();
        let mut keys = Vec::new();
        float_keys(&defaults, "", &mut keys);
        assert!(keys.len() >= 15, "{keys:?}");
        for (key, index) in &keys {
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                let mut config = defaults.clone();
                let mut slot = &mut config;
                for part in key.split('.') {
                    slot = slot.get_mut(part).unwrap();
                }
                if let Some(i) = index {
                    slot = slot.get_mut(*i).unwrap();
                }
                *slot = toml::Value::Float(bad);
                let text = toml::to_string(&config).unwrap();
                let err = Config::parse(&text).expect_err(&format!("{key} = {bad} was accepted"));
                assert!(err.contains(key.as_str()), "{key} = {bad}: {err}");
            }
        }
    }

    #[test]
    fn example_config_is_valid_and_shows_the_recipe_defaults() {
        let text = include_str!("../../config/honeycombd.toml");
        let example = Config::parse(text).unwrap();
        // The example is where users read what a recipe does by default.
        let defaults = Config::default();
        assert_eq!(example.recipe.graph, defaults.recipe.graph);
        assert_eq!(example.recipe.paper, defaults.recipe.paper);
        assert_eq!(example.map, defaults.map);
    }
}
