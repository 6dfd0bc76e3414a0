//! The renderer's configuration: TOML-readable, every key with a default, validated with
//! errors that name the key.

use crate::error::{Result, SynthError};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The lighting condition of a traversal. The same street seed renders in every condition.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Condition {
    /// Sun and sky; street lamps and car lights off.
    Day,
    /// A low, dim sun and sky; street lamps, headlights and some windows on.
    Dusk,
    /// No sun, faint sky glow; street lamps, the ego car's headlights, other cars' lights, lit windows.
    Night,
}

impl Condition {
    /// Every condition, in the order day, dusk, night.
    pub const ALL: [Condition; 3] = [Condition::Day, Condition::Dusk, Condition::Night];

    /// The lower-case name used in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Condition::Day => "day",
            Condition::Dusk => "dusk",
            Condition::Night => "night",
        }
    }

    /// Whether street lamps and car lights are on.
    pub fn lights_on(self) -> bool {
        self != Condition::Day
    }
}

impl std::str::FromStr for Condition {
    type Err = SynthError;
    fn from_str(s: &str) -> Result<Self> {
        Condition::ALL.into_iter().find(|c| c.name() == s).ok_or_else(|| {
            SynthError::config("condition", format!("unknown condition {s:?} (expected day, dusk or night)"))
        })
    }
}

impl std::fmt::Display for Condition {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The ego car's speed profile.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpeedConfig {
    /// Slowest cruising speed, m/s.
    pub min: f64,
    /// Fastest cruising speed, m/s.
    pub max: f64,
    /// Mean number of full stops per kilometre.
    pub stops_per_km: f64,
}

impl Default for SpeedConfig {
    fn default() -> Self {
        SpeedConfig { min: 3.0, max: 12.0, stops_per_km: 3.0 }
    }
}

/// Auto-exposure (gain that follows the mean brightness with a lag) or a fixed exposure.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExposureConfig {
    /// Adapt the exposure to the scene; when false `fixed` is used for every frame.
    pub auto: bool,
    /// The exposure (linear gain `e`) when `auto` is false.
    pub fixed: f64,
    /// Auto-exposure's target for the mean linear signal (highlights clipped).
    pub target: f64,
    /// Fraction of the (log) exposure error corrected per frame: the lag.
    pub adaptation: f64,
    /// Largest exposure auto-exposure may choose (exposure time x analogue gain).
    pub max: f64,
}

impl Default for ExposureConfig {
    fn default() -> Self {
        ExposureConfig { auto: true, fixed: 1.0, target: 0.18, adaptation: 0.3, max: 60.0 }
    }
}

/// Sensor noise in the linear domain: Poisson shot noise plus Gaussian read noise, both
/// amplified by the analogue gain (so dark, high-gain night frames have low SNR).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseConfig {
    /// Add noise to the `rgb` images (the `clean` images never have it).
    pub enabled: bool,
    /// Electrons at saturation (signal 1.0) at unit gain.
    pub full_well_electrons: f64,
    /// Read noise standard deviation in electrons.
    pub read_noise_electrons: f64,
    /// Multiplies the analogue gain seen by the noise: 1 is the default camera, larger is noisier.
    pub gain_multiplier: f64,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig { enabled: true, full_well_electrons: 4000.0, read_noise_electrons: 4.0, gain_multiplier: 1.0 }
    }
}

/// Motion blur by averaging sub-frame renders over the exposure time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BlurConfig {
    /// Average sub-frames over the exposure time.
    pub enabled: bool,
    /// Most sub-frames per frame (fewer when the image moves less than a pixel).
    pub subframes: usize,
}

impl Default for BlurConfig {
    fn default() -> Self {
        BlurConfig { enabled: false, subframes: 5 }
    }
}

/// Other road users.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrafficConfig {
    /// Oncoming cars per kilometre of route.
    pub oncoming_per_km: f64,
    /// Cars ahead in the ego lane, driving away faster than the ego car.
    pub ahead: usize,
    /// Fraction of the parking strip's slots holding a parked car.
    pub parked_fraction: f64,
}

impl Default for TrafficConfig {
    fn default() -> Self {
        TrafficConfig { oncoming_per_km: 14.0, ahead: 2, parked_fraction: 0.25 }
    }
}

/// Geographically disjoint train / val / test splits by distance along the route.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SplitConfig {
    /// Fraction of the travelled distance for validation (after train).
    pub val_fraction: f64,
    /// Fraction of the travelled distance for test (at the end).
    pub test_fraction: f64,
    /// Metres of route left out between consecutive splits (at most a tenth of the route).
    pub gap_m: f64,
    /// Keyframes are at least this far apart by travelled distance, metres.
    pub min_keyframe_distance: f64,
}

impl Default for SplitConfig {
    fn default() -> Self {
        SplitConfig { val_fraction: 0.1, test_fraction: 0.2, gap_m: 30.0, min_keyframe_distance: 0.5 }
    }
}

/// Everything that determines a rendered sequence. Same config, same bytes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SynthConfig {
    /// Street layout, traffic and noise seed. The same seed gives the same street in every condition.
    pub seed: u64,
    /// Day, dusk or night.
    pub condition: Condition,
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Number of frames.
    pub frames: usize,
    /// Frames per second (RobotCar's stereo camera: 16 Hz).
    pub frame_rate: f64,
    /// Timestamp of the first frame, microseconds.
    pub start_timestamp_us: u64,
    /// Ego speed profile.
    pub speed: SpeedConfig,
    /// Exposure control.
    pub exposure: ExposureConfig,
    /// Sensor noise.
    pub noise: NoiseConfig,
    /// Motion blur.
    pub motion_blur: BlurConfig,
    /// Vignetting strength: V(u) = 1 - strength r^2 with r = 1 at the image corners; 0 turns it off.
    pub vignetting: f64,
    /// Bloom strength around saturated light sources; 0 turns it off.
    pub bloom: f64,
    /// Standard deviation of the lens's point-spread function, pixels (0 = perfectly sharp).
    pub optical_blur_px: f64,
    /// Scale of the specular term (1 = default materials, 0 = purely diffuse).
    pub specular: f64,
    /// Other road users.
    pub traffic: TrafficConfig,
    /// Splits.
    pub split: SplitConfig,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            seed: 1,
            condition: Condition::Day,
            width: 320,
            height: 192,
            frames: 200,
            frame_rate: 16.0,
            start_timestamp_us: 1_400_000_000_000_000,
            speed: SpeedConfig::default(),
            exposure: ExposureConfig::default(),
            noise: NoiseConfig::default(),
            motion_blur: BlurConfig::default(),
            vignetting: 0.25,
            bloom: 0.15,
            optical_blur_px: 0.6,
            specular: 1.0,
            traffic: TrafficConfig::default(),
            split: SplitConfig::default(),
        }
    }
}

fn finite_in(key: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(SynthError::config(key, format!("must be in [{lo}, {hi}], got {v}")))
    }
}

impl SynthConfig {
    /// Parses a TOML document (`origin` names it in errors) and validates it.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self> {
        let config: SynthConfig = toml::from_str(text)
            .map_err(|e| SynthError::ConfigFile { path: origin.to_path_buf(), reason: e.to_string() })?;
        config.validate()?;
        Ok(config)
    }

    /// Reads and validates a TOML file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| SynthError::io(path, e))?;
        Self::from_toml(&text, path)
    }

    /// The configuration as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Checks every value; the error names the offending key.
    pub fn validate(&self) -> Result<()> {
        if self.width < 16 || self.height < 16 || self.width > 8192 || self.height > 8192 {
            return Err(SynthError::config(
                "width/height",
                format!("image size must be 16..=8192 pixels each way, got {}x{}", self.width, self.height),
            ));
        }
        if self.frames == 0 {
            return Err(SynthError::config("frames", "must be at least 1"));
        }
        finite_in("frame_rate", self.frame_rate, 1.0, 1000.0)?;
        let s = &self.speed;
        finite_in("speed.min", s.min, 0.5, 40.0)?;
        finite_in("speed.max", s.max, 0.5, 40.0)?;
        if s.min > s.max {
            return Err(SynthError::config("speed.min", format!("{} is above speed.max = {}", s.min, s.max)));
        }
        finite_in("speed.stops_per_km", s.stops_per_km, 0.0, 50.0)?;
        let e = &self.exposure;
        finite_in("exposure.fixed", e.fixed, 1e-6, 1e6)?;
        finite_in("exposure.target", e.target, 1e-4, 1.0)?;
        finite_in("exposure.adaptation", e.adaptation, 1e-3, 1.0)?;
        finite_in("exposure.max", e.max, 1e-3, 1e6)?;
        let n = &self.noise;
        finite_in("noise.full_well_electrons", n.full_well_electrons, 1.0, 1e7)?;
        finite_in("noise.read_noise_electrons", n.read_noise_electrons, 0.0, 1e4)?;
        finite_in("noise.gain_multiplier", n.gain_multiplier, 0.0, 1e4)?;
        if self.motion_blur.subframes == 0 || self.motion_blur.subframes > 64 {
            return Err(SynthError::config(
                "motion_blur.subframes",
                format!("must be 1..=64, got {}", self.motion_blur.subframes),
            ));
        }
        finite_in("vignetting", self.vignetting, 0.0, 0.9)?;
        finite_in("bloom", self.bloom, 0.0, 10.0)?;
        finite_in("optical_blur_px", self.optical_blur_px, 0.0, 10.0)?;
        finite_in("specular", self.specular, 0.0, 10.0)?;
        let t = &self.traffic;
        finite_in("traffic.oncoming_per_km", t.oncoming_per_km, 0.0, 200.0)?;
        if t.ahead > 20 {
            return Err(SynthError::config("traffic.ahead", format!("at most 20 cars, got {}", t.ahead)));
        }
        finite_in("traffic.parked_fraction", t.parked_fraction, 0.0, 1.0)?;
        let sp = &self.split;
        finite_in("split.val_fraction", sp.val_fraction, 0.0, 1.0)?;
        finite_in("split.test_fraction", sp.test_fraction, 0.0, 1.0)?;
        if sp.val_fraction + sp.test_fraction > 1.0 {
            return Err(SynthError::config("split.test_fraction", "val_fraction + test_fraction exceeds 1"));
        }
        finite_in("split.gap_m", sp.gap_m, 0.0, 1e5)?;
        finite_in("split.min_keyframe_distance", sp.min_keyframe_distance, 0.0, 1e3)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_file_is_an_io_error_that_keeps_its_cause() {
        let path = Path::new("no/such/synth.toml");
        match SynthConfig::from_file(path) {
            Err(SynthError::Io { path: p, source }) => {
                assert_eq!(p, path);
                assert_eq!(source.kind(), std::io::ErrorKind::NotFound);
            }
            other => panic!("expected SynthError::Io, got {other:?}"),
        }
    }

    #[test]
    fn toml_round_trip_and_errors_name_the_key() {
        let c = SynthConfig { condition: Condition::Night, seed: 7, ..Default::default() };
        let back = SynthConfig::from_toml(&c.to_toml(), Path::new("x.toml")).unwrap();
        assert_eq!(back, c);
        let partial =
            SynthConfig::from_toml("condition = \"dusk\"\n[speed]\nmax = 9.0\n", Path::new("p.toml")).unwrap();
        assert_eq!((partial.condition, partial.speed.max, partial.speed.min), (Condition::Dusk, 9.0, 3.0));

        let unknown = SynthConfig::from_toml("[speed]\nmaximum = 3.0\n", Path::new("u.toml")).unwrap_err().to_string();
        assert!(unknown.contains("u.toml") && unknown.contains("maximum"), "{unknown}");
        let cond = SynthConfig::from_toml("condition = \"noon\"\n", Path::new("c.toml")).unwrap_err().to_string();
        assert!(cond.contains("noon") && cond.contains("line 1"), "{cond}");
        let zero = SynthConfig { width: 0, ..Default::default() }.validate().unwrap_err().to_string();
        assert!(zero.contains("width"), "{zero}");
        let fast = SynthConfig { speed: SpeedConfig { max: 90.0, ..Default::default() }, ..Default::default() };
        assert!(fast.validate().unwrap_err().to_string().contains("speed.max"));
        let inverted =
            SynthConfig { speed: SpeedConfig { min: 10.0, max: 5.0, ..Default::default() }, ..Default::default() };
        assert!(inverted.validate().unwrap_err().to_string().contains("speed.min"));
        assert!("night".parse::<Condition>().is_ok());
        assert!("evening".parse::<Condition>().unwrap_err().to_string().contains("evening"));
    }
}
