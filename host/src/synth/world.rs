//! The world file (TOML): city layout, traffic, robot, sensors and the runs to record.
//! Every field has a default, so a world file only states what it changes; unknown keys
//! are refused (a typo must not silently fall back to a default).

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::SynthError;

/// The world file bundled for tests: a few dozen frames.
pub const SMALL_WORLD: &str = include_str!("../../../worlds/small.toml");
/// The demo world compiled into the binary.
pub const DEFAULT_WORLD: &str = include_str!("../../../worlds/default.toml");

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct World {
    pub name: String,
    /// Seed of the city layout (streets, buildings, furniture, textures).
    pub seed: u64,
    pub city: CityConfig,
    pub traffic: TrafficConfig,
    pub robot: RobotConfig,
    pub camera: CameraConfig,
    pub lidar: LidarConfig,
    pub slam: SlamConfig,
    pub detector: DetectorConfig,
    /// Light of every run: `varied` (each run draws sun, 30 % of runs overcast), `sunny`,
    /// `overcast` or `dusk` (low warm sun, dim sky, high gain and sensor noise).
    pub light: LightPreset,
    /// How the random draws split into streams: `independent` (the default; the city
    /// layout from `seed` alone, the scenery from its own stream, and per run the route,
    /// every pedestrian, every vehicle, the light, the sensor noise and the detector from
    /// streams of the run's own, so adding a run or changing a run's traffic leaves the city
    /// and every other draw as it was) or `shared` (the first worlds' scheme, kept so that
    /// their recordings are reproduced byte for byte: one stream per run that every draw
    /// advances).
    pub streams: StreamScheme,
    /// Recording runs in this city; each has its own seed (robot route, traffic,
    /// lighting), so training and held-out evaluation runs never share a trajectory.
    pub runs: Vec<RunConfig>,
}

/// See [`World::streams`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StreamScheme {
    #[default]
    Independent,
    Shared,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CityConfig {
    pub blocks_x: u32,
    pub blocks_y: u32,
    pub block_min_m: f64,
    pub block_max_m: f64,
    pub lane_width_m: f64,
    /// Share of roads with two lanes per direction (others: one).
    pub four_lane_share: f64,
    /// Share of road segments with a parking strip on each side.
    pub parking_share: f64,
    pub sidewalk_min_m: f64,
    pub sidewalk_max_m: f64,
    pub curb_height_m: f64,
    /// Share of interior blocks that are pedestrian plazas.
    pub plaza_share: f64,
    /// Probability that an intersection arm has a zebra crossing.
    pub zebra_share: f64,
    /// Probability that an intersection arm has a signalled crossing (if not zebra).
    pub signal_share: f64,
    /// Probability of a mid-block crossing on a road segment.
    pub midblock_share: f64,
    pub crossing_width_m: f64,
    pub trees_per_100m: f64,
    pub poles_per_100m: f64,
    pub benches_per_100m: f64,
    /// Parked cars per 100 m of parking strip.
    pub parked_per_100m: f64,
    pub building_min_height_m: f64,
    pub building_max_height_m: f64,
    /// Share of building lots replaced by a wall with a yard behind.
    pub wall_share: f64,
    /// Range of the asphalt base grey (0 = black, 1 = white), drawn per road.
    pub asphalt_grey: [f64; 2],
    /// Sidewalk and plaza pavings to draw from, uniformly.
    pub pavings: Vec<PavingKind>,
    /// Facade colours: `mixed` (sandstone, brick, render, grey), `brick` or `pale`.
    pub facades: FacadePalette,
}

/// The light a world's runs are recorded under.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LightPreset {
    Varied,
    Sunny,
    Overcast,
    Dusk,
}

/// A sidewalk paving texture.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PavingKind {
    /// Square concrete slabs.
    Slabs,
    /// Small grey setts.
    Setts,
    /// Red-brown clinker.
    Clinker,
    /// Beige rectangular slabs.
    Beige,
    /// Asphalt, as dark as the road: only context tells it apart.
    Asphalt,
    /// Charcoal slabs.
    Charcoal,
    /// Poured concrete with expansion joints every 1.5 m.
    Concrete,
    /// Large pale granite flags.
    Granite,
}

/// Facade colour palettes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FacadePalette {
    Mixed,
    Brick,
    Pale,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrafficConfig {
    pub pedestrians: u32,
    pub vehicles: u32,
    /// Share of pedestrians that cross roads away from crossings.
    pub jaywalk_share: f64,
    pub pedestrian_speed_mps: [f64; 2],
    pub vehicle_speed_mps: [f64; 2],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    pub speed_mps: f64,
    pub base_width_m: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    pub width: u32,
    pub height: u32,
    pub rate_hz: f64,
    pub hfov_deg: f64,
    pub distortion: [f64; 5],
    /// Camera position in the base frame (x forward, y left, z up).
    pub position_m: [f64; 3],
    /// Downward pitch of the optical axis.
    pub pitch_deg: f64,
    /// Render range; beyond it the camera sees sky.
    pub max_range_m: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LidarConfig {
    pub beams: u32,
    pub rate_hz: f64,
    pub min_elevation_deg: f64,
    pub max_elevation_deg: f64,
    pub azimuth_step_deg: f64,
    pub max_range_m: f64,
    pub range_noise_m: f64,
    pub dropout: f64,
    pub position_m: [f64; 3],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlamConfig {
    pub rate_hz: f64,
    /// Amplitude of the slowly varying position error.
    pub drift_m: f64,
    pub drift_yaw_deg: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorConfig {
    pub miss_rate: f64,
    pub false_positives_per_frame: f64,
    /// Box noise, as a fraction of the box size (1 sigma).
    pub box_noise: f64,
    pub min_height_px: f64,
    pub min_visibility: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    pub name: String,
    pub seed: u64,
    pub camera_frames: u32,
    /// "train" or "eval" (written to the run's meta.toml; the demo trains on the `train`
    /// runs and holds the `eval` runs out).
    pub split: String,
    /// Pedestrians of this run (default: `traffic.pedestrians`).
    pub pedestrians: Option<u32>,
    /// Moving vehicles of this run (default: `traffic.vehicles`).
    pub vehicles: Option<u32>,
    /// Light of this run (default: the world's `light`): another time of day.
    pub light: Option<LightPreset>,
    /// Runs whose robot routes this run's robot keeps off: it starts away from them and
    /// takes a sidewalk or crossing they used only where no other way goes on (held-out
    /// runs on routes no training run takes). Each named run must avoid none itself;
    /// needs `streams = "independent"`.
    pub avoid_routes_of: Vec<String>,
}

impl Default for World {
    fn default() -> Self {
        World {
            name: "city".into(),
            seed: 1,
            city: CityConfig::default(),
            traffic: TrafficConfig::default(),
            robot: RobotConfig::default(),
            camera: CameraConfig::default(),
            lidar: LidarConfig::default(),
            slam: SlamConfig::default(),
            detector: DetectorConfig::default(),
            light: LightPreset::Varied,
            streams: StreamScheme::Independent,
            runs: vec![RunConfig::default()],
        }
    }
}

impl Default for CityConfig {
    fn default() -> Self {
        CityConfig {
            blocks_x: 3,
            blocks_y: 3,
            block_min_m: 40.0,
            block_max_m: 65.0,
            lane_width_m: 3.2,
            four_lane_share: 0.3,
            parking_share: 0.4,
            sidewalk_min_m: 3.0,
            sidewalk_max_m: 5.5,
            curb_height_m: 0.12,
            plaza_share: 0.2,
            zebra_share: 0.55,
            signal_share: 0.6,
            midblock_share: 0.4,
            crossing_width_m: 4.0,
            trees_per_100m: 7.0,
            poles_per_100m: 5.0,
            benches_per_100m: 2.0,
            parked_per_100m: 8.0,
            building_min_height_m: 7.0,
            building_max_height_m: 24.0,
            wall_share: 0.15,
            asphalt_grey: [0.27, 0.46],
            pavings: vec![
                PavingKind::Slabs,
                PavingKind::Setts,
                PavingKind::Clinker,
                PavingKind::Beige,
                PavingKind::Asphalt,
                PavingKind::Charcoal,
                PavingKind::Concrete,
            ],
            facades: FacadePalette::Mixed,
        }
    }
}

impl Default for TrafficConfig {
    fn default() -> Self {
        TrafficConfig {
            pedestrians: 60,
            vehicles: 18,
            jaywalk_share: 0.1,
            pedestrian_speed_mps: [0.9, 1.6],
            vehicle_speed_mps: [6.0, 11.0],
        }
    }
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            speed_mps: 1.4,
            base_width_m: 0.6,
        }
    }
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            width: 320,
            height: 240,
            rate_hz: 5.0,
            hfov_deg: 75.0,
            distortion: [-0.05, 0.01, 0.0, 0.0, 0.0],
            position_m: [0.25, 0.0, 1.45],
            pitch_deg: 12.0,
            max_range_m: 120.0,
        }
    }
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig {
            beams: 32,
            rate_hz: 10.0,
            min_elevation_deg: -30.67,
            max_elevation_deg: 10.67,
            azimuth_step_deg: 0.4,
            max_range_m: 80.0,
            range_noise_m: 0.01,
            dropout: 0.01,
            position_m: [0.0, 0.0, 1.8],
        }
    }
}

impl Default for SlamConfig {
    fn default() -> Self {
        SlamConfig {
            rate_hz: 1.0,
            drift_m: 0.05,
            drift_yaw_deg: 0.3,
        }
    }
}

impl Default for DetectorConfig {
    fn default() -> Self {
        DetectorConfig {
            miss_rate: 0.08,
            false_positives_per_frame: 0.3,
            box_noise: 0.04,
            min_height_px: 10.0,
            min_visibility: 0.25,
        }
    }
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            name: "train".into(),
            seed: 1,
            camera_frames: 50,
            split: "train".into(),
            pedestrians: None,
            vehicles: None,
            light: None,
            avoid_routes_of: Vec::new(),
        }
    }
}

impl World {
    /// Parses a world file; `path` names it in errors.
    pub fn parse(path: &Path, text: &str) -> Result<World, SynthError> {
        let world: World = toml::from_str(text).map_err(|e| SynthError::World {
            path: path.to_path_buf(),
            location: crate::recording::calib_toml_location(text, &e),
            message: e.message().to_string(),
        })?;
        world.validate(path)?;
        Ok(world)
    }

    pub fn read(path: &Path) -> Result<World, SynthError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| SynthError::Io(crate::fsutil::PathError::new(path, e)))?;
        Self::parse(path, &text)
    }

    fn validate(&self, path: &Path) -> Result<(), SynthError> {
        let err = |field: &str, expected: &str, found: String| SynthError::World {
            path: path.to_path_buf(),
            location: format!("field {field}"),
            message: format!("expected {expected}, found {found}"),
        };
        let c = &self.city;
        if !(1..=12).contains(&c.blocks_x) || !(1..=12).contains(&c.blocks_y) {
            return Err(err(
                "city.blocks_x/blocks_y",
                "1 to 12 blocks",
                format!("{}x{}", c.blocks_x, c.blocks_y),
            ));
        }
        if !(c.block_min_m >= 20.0 && c.block_max_m >= c.block_min_m && c.block_max_m <= 300.0) {
            return Err(err(
                "city.block_min_m/block_max_m",
                "20 <= min <= max <= 300",
                format!("{} / {}", c.block_min_m, c.block_max_m),
            ));
        }
        let [g0, g1] = c.asphalt_grey;
        if !(0.05 <= g0 && g0 <= g1 && g1 <= 0.9) {
            return Err(err(
                "city.asphalt_grey",
                "[min, max] with 0.05 <= min <= max <= 0.9",
                format!("{:?}", c.asphalt_grey),
            ));
        }
        if c.pavings.is_empty() {
            return Err(err("city.pavings", "at least one paving", "[]".into()));
        }
        if !(c.sidewalk_min_m >= 2.0
            && c.sidewalk_max_m >= c.sidewalk_min_m
            && c.sidewalk_max_m <= 10.0)
        {
            return Err(err(
                "city.sidewalk_min_m/sidewalk_max_m",
                "2 <= min <= max <= 10",
                format!("{} / {}", c.sidewalk_min_m, c.sidewalk_max_m),
            ));
        }
        if !(c.crossing_width_m >= 2.0 && c.crossing_width_m <= c.sidewalk_min_m + 1.0) {
            return Err(err(
                "city.crossing_width_m",
                "2 m up to sidewalk_min_m + 1 m",
                format!("{}", c.crossing_width_m),
            ));
        }
        if !(c.lane_width_m >= 2.5 && c.lane_width_m <= 4.5) {
            return Err(err(
                "city.lane_width_m",
                "2.5 to 4.5",
                format!("{}", c.lane_width_m),
            ));
        }
        if !(c.curb_height_m >= 0.0 && c.curb_height_m <= 0.3) {
            return Err(err(
                "city.curb_height_m",
                "0 to 0.3",
                format!("{}", c.curb_height_m),
            ));
        }
        let cam = &self.camera;
        if !(16..=1280).contains(&cam.width) || !(16..=960).contains(&cam.height) {
            return Err(err(
                "camera.width/height",
                "16x16 up to 1280x960",
                format!("{}x{}", cam.width, cam.height),
            ));
        }
        if !(cam.hfov_deg > 10.0 && cam.hfov_deg < 120.0) {
            return Err(err(
                "camera.hfov_deg",
                "10 to 120",
                format!("{}", cam.hfov_deg),
            ));
        }
        if !(cam.rate_hz > 0.0 && cam.rate_hz <= 60.0) {
            return Err(err(
                "camera.rate_hz",
                "0 < rate <= 60",
                format!("{}", cam.rate_hz),
            ));
        }
        let l = &self.lidar;
        if !((1..=128).contains(&l.beams)
            && l.rate_hz > 0.0
            && l.rate_hz <= 30.0
            && (0.05..=10.0).contains(&l.azimuth_step_deg))
        {
            return Err(err(
                "lidar.beams/rate_hz/azimuth_step_deg",
                "1-128 beams, 0-30 Hz, 0.05-10 deg",
                format!("{} / {} / {}", l.beams, l.rate_hz, l.azimuth_step_deg),
            ));
        }
        if !(l.max_elevation_deg > l.min_elevation_deg) {
            return Err(err(
                "lidar.min_elevation_deg/max_elevation_deg",
                "min < max",
                format!("{} / {}", l.min_elevation_deg, l.max_elevation_deg),
            ));
        }
        if !(self.slam.rate_hz > 0.0 && self.slam.rate_hz <= 100.0) {
            return Err(err(
                "slam.rate_hz",
                "0 < rate <= 100",
                format!("{}", self.slam.rate_hz),
            ));
        }
        if !(self.robot.speed_mps > 0.1 && self.robot.speed_mps < 5.0) {
            return Err(err(
                "robot.speed_mps",
                "0.1 to 5",
                format!("{}", self.robot.speed_mps),
            ));
        }
        if self.runs.is_empty() {
            return Err(err("runs", "at least one [[runs]] table", "none".into()));
        }
        for (i, r) in self.runs.iter().enumerate() {
            if r.camera_frames == 0 || r.camera_frames > 100_000 {
                return Err(err(
                    &format!("runs[{i}].camera_frames"),
                    "1 to 100000",
                    format!("{}", r.camera_frames),
                ));
            }
            if r.name.is_empty()
                || !r
                    .name
                    .chars()
                    .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-')
            {
                return Err(err(
                    &format!("runs[{i}].name"),
                    "a non-empty name of letters, digits, '-' and '_'",
                    format!("{:?}", r.name),
                ));
            }
            if self.runs.iter().take(i).any(|o| o.name == r.name) {
                return Err(err(
                    &format!("runs[{i}].name"),
                    "a unique run name",
                    format!("{:?}", r.name),
                ));
            }
            for name in &r.avoid_routes_of {
                let field = format!("runs[{i}].avoid_routes_of");
                if self.streams == StreamScheme::Shared {
                    return Err(err(
                        &field,
                        "no routes to avoid in a world with streams = \"shared\"",
                        format!("{name:?}"),
                    ));
                }
                match self.runs.iter().find(|o| &o.name == name) {
                    None => {
                        return Err(err(
                            &field,
                            "names of runs of this world",
                            format!("{name:?}"),
                        ))
                    }
                    Some(o) if o.name == r.name || !o.avoid_routes_of.is_empty() => {
                        return Err(err(
                            &field,
                            "other runs that avoid no routes themselves",
                            format!("{name:?}"),
                        ))
                    }
                    Some(_) => {}
                }
            }
        }
        for (field, v) in [
            ("traffic.jaywalk_share", self.traffic.jaywalk_share),
            ("city.plaza_share", c.plaza_share),
            ("city.zebra_share", c.zebra_share),
            ("city.signal_share", c.signal_share),
            ("city.midblock_share", c.midblock_share),
            ("detector.miss_rate", self.detector.miss_rate),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(err(field, "a share between 0 and 1", format!("{v}")));
            }
        }
        Ok(())
    }
}
