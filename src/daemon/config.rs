//! The daemon's one TOML configuration file: its sections (camera, recipe, pipeline, output,
//! serial, calibration, map, logging), loading with the failing key's path, and range checks.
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

    /// Parses and validates config text; the error names the key path and the reason.
    pub fn parse(text: &str) -> Result<Config, String> {
        let deserializer = toml::Deserializer::new(text);
        let config: Config = serde_path_to_error::deserialize(deserializer).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            let reason = inner.message().to_string();
            let line = inner
                .span()
                .map(|s| format!(" (line {})", text[..s.start].lines().count().max(1)))
                .unwrap_or_default();
            if path == "." || path.is_empty() {
                format!("{reason}{line}")
            } else {
                format!("key `{path}`: {reason}{line}")
            }
        })?;
        config.validate().map_err(|i| i.to_string())?;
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
        Ok(())
    }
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
    fn wrong_type_is_named_with_its_path() {
        let err = Config::parse("[pipeline]\nworkers = \"many\"\n").unwrap_err();
        assert!(err.contains("pipeline.workers"), "{err}");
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
