//! Ball files: the ball's and the court's constants of the estimator's model
//! as data (TOML; `fixtures/ball.toml` is the built-in one and the form),
//! each value with its uncertainty and its source.

use ballrig_estimator::physics::{BallParams, Bounce, SlipBounce, SLIP_SMOOTH};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The built-in ball: published values (fixtures/ball.toml).
pub const BUILT_IN: &str = include_str!("../../fixtures/ball.toml");

/// The session metadata key that carries a ball file's text (`ballrig
/// import csv --ball`); a replay or `serve` without `--ball` uses it.
pub const METADATA_KEY: &str = "ball";

/// Normal speeds over which the restitution law must stay a restitution
/// (in (0, 1)), m/s: a serve's bounce reaches about 15 m/s, twice that is
/// margin.
pub const MAX_NORMAL_SPEED: f64 = 30.0;

/// The bounce a replay, `serve` and the gate use unless told: the
/// friction-limited one (on the default fixture it takes the factor
/// graph's second landing at stage 2 from 0.888 m to 0.472 m without a
/// spin prior, first landings within 0.3 mm; README).
pub const DEFAULT_BOUNCE: BounceKind = BounceKind::Slip;

/// Whether the factor graph learns the court's constants (e_0, e_1, mu)
/// online, as variables under the ball file's values and sigmas, each
/// flight's posterior the next one's prior (the learnable bounce factor);
/// only with the friction-limited bounce.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum CourtKind {
    /// Held at the ball file's values.
    Fixed,
    /// Variables of the graph, refined flight by flight.
    Learned,
}

impl CourtKind {
    pub fn name(self) -> &'static str {
        match self {
            CourtKind::Fixed => "fixed",
            CourtKind::Learned => "learned",
        }
    }
}

/// Each constant's physical range's upper end (its lower is 0, or set by
/// the restitution law) and why: a value or sigma past it is refused,
/// naming the file and key. A sigma is at most the range's width.
fn range_of(key: &str) -> (&'static str, f64) {
    match key {
        "drag_coefficient" => (
            "a sphere's C_D stays below 1.5 at any speed a ball flies",
            2.0,
        ),
        "lift_scale" => ("5 times the published lift curve is beyond any ball", 5.0),
        "friction" => ("rubber on concrete is about 1", 2.0),
        "restitution_e0" => ("a restitution is in (0, 1)", 1.0),
        // e0 - 30 e1 in (0, 1) keeps e1 within (-1/30, 1/30).
        "restitution_e1" => ("e_z must stay a restitution to 30 m/s", 1.0 / 15.0),
        _ => ("", f64::INFINITY),
    }
}

/// Smallest prior std of a learned constant: a sigma of 0 in a ball file
/// holds its value (this tight) rather than dividing by zero.
const MIN_COURT_SIGMA: f64 = 1e-6;

/// Whether replays, `serve` and the gate learn the court unless told:
/// they do (on the training seeds it takes the factor graph's second
/// landing at stage 2 from 0.286 to 0.226 m with the true spin as the
/// prior, every session better; docs/figures.md).
pub const DEFAULT_COURT: CourtKind = CourtKind::Learned;

/// Which bounce the estimator's model applies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum BounceKind {
    /// The published tracker's: the ball grips and leaves rolling, e_z 0.79.
    Grip,
    /// Friction-limited: grips within mu J_n, slides beyond, the ball file's
    /// restitution law and friction.
    Slip,
}

impl BounceKind {
    pub fn name(self) -> &'static str {
        match self {
            BounceKind::Grip => "grip",
            BounceKind::Slip => "slip",
        }
    }
}

/// One constant: its value, its standard uncertainty, where it came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Value {
    pub value: f64,
    pub sigma: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
}

/// A ball file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ball {
    /// C_D.
    pub drag_coefficient: Value,
    /// Scale of the Magnus lift's C_L(S).
    pub lift_scale: Value,
    /// e(v_n) = e0 - e1 v_n.
    pub restitution_e0: Value,
    pub restitution_e1: Value,
    /// Court friction mu.
    pub friction: Value,
}

/// Why a ball file was refused: the file and the key.
#[derive(Debug, thiserror::Error)]
pub enum BallError {
    #[error("{file}: cannot read: {source}")]
    Read {
        file: String,
        source: std::io::Error,
    },
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: key `{key}`: {why}")]
    Value {
        file: String,
        key: &'static str,
        why: String,
    },
}

impl Ball {
    /// The built-in ball.
    pub fn built_in() -> Self {
        Self::parse("built-in ball (fixtures/ball.toml)", BUILT_IN)
            .expect("the built-in ball is valid")
    }

    /// Reads and checks a ball file.
    pub fn read(path: &Path) -> Result<Self, BallError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| BallError::Read {
            file: file.clone(),
            source,
        })?;
        Self::parse(&file, &text)
    }

    /// Parses and checks a ball file's text; `file` names it in errors.
    pub fn parse(file: &str, text: &str) -> Result<Self, BallError> {
        let ball: Ball = toml::from_str(text).map_err(|e| BallError::Parse {
            file: file.to_owned(),
            message: e.to_string().trim_end().replace('\n', " "),
        })?;
        ball.check(file)?;
        Ok(ball)
    }

    /// The first constant out of its range and why, if any: what `parse`
    /// refuses a file for.
    pub fn refusal(&self) -> Option<(&'static str, String)> {
        match self.check("") {
            Err(BallError::Value { key, why, .. }) => Some((key, why)),
            _ => None,
        }
    }

    /// One constant by its key.
    pub fn get(&self, key: &str) -> &Value {
        match key {
            "drag_coefficient" => &self.drag_coefficient,
            "lift_scale" => &self.lift_scale,
            "restitution_e0" => &self.restitution_e0,
            "restitution_e1" => &self.restitution_e1,
            _ => &self.friction,
        }
    }

    /// Sets one constant by its key.
    pub fn set(&mut self, key: &str, v: Value) {
        match key {
            "drag_coefficient" => self.drag_coefficient = v,
            "lift_scale" => self.lift_scale = v,
            "restitution_e0" => self.restitution_e0 = v,
            "restitution_e1" => self.restitution_e1 = v,
            _ => self.friction = v,
        }
    }

    fn check(&self, file: &str) -> Result<(), BallError> {
        let bad = |key, why: String| {
            Err(BallError::Value {
                file: file.to_owned(),
                key,
                why,
            })
        };
        for (key, v) in self.values() {
            if !v.value.is_finite() {
                return bad(key, format!("value {} is not a number", v.value));
            }
            let width = range_of(key).1;
            if !(v.sigma.is_finite() && v.sigma >= 0.0 && v.sigma <= width) {
                return bad(
                    key,
                    format!("sigma {} must be finite, >= 0 and at most {width}", v.sigma),
                );
            }
        }
        for (key, what) in [
            ("drag_coefficient", "C_D"),
            ("lift_scale", "the lift curve's scale"),
            ("friction", "mu"),
        ] {
            let v = self.value_of(key);
            let (why, hi) = range_of(key);
            let lo_ok = if key == "lift_scale" {
                v >= 0.0
            } else {
                v > 0.0
            };
            if !(lo_ok && v <= hi) {
                let lo = if key == "lift_scale" { "[0" } else { "(0" };
                return bad(key, format!("{what} {v} must be in {lo}, {hi}] ({why})"));
            }
        }
        let (e0, e1) = (self.restitution_e0.value, self.restitution_e1.value);
        if !(e0 > 0.0 && e0 < 1.0) {
            return bad(
                "restitution_e0",
                format!("e_z at rest {e0} must be in (0, 1)"),
            );
        }
        let fast = e0 - e1 * MAX_NORMAL_SPEED;
        if !(fast > 0.0 && fast < 1.0) {
            return bad(
                "restitution_e1",
                format!("e_z = {e0} - {e1} v_n is {fast} at {MAX_NORMAL_SPEED} m/s: must stay in (0, 1)"),
            );
        }
        Ok(())
    }

    /// The ball a session's metadata carries (key [`METADATA_KEY`], the
    /// ball file's text), checked; `None` when it carries none.
    pub fn of_session(
        session: &Path,
        metadata: &std::collections::BTreeMap<String, String>,
    ) -> Result<Option<Self>, BallError> {
        metadata
            .get(METADATA_KEY)
            .map(|text| {
                Self::parse(
                    &format!("{} (its metadata's `{METADATA_KEY}`)", session.display()),
                    text,
                )
            })
            .transpose()
    }

    /// Every constant by its key.
    fn value_of(&self, key: &str) -> f64 {
        self.get(key).value
    }

    pub fn values(&self) -> [(&'static str, &Value); 5] {
        [
            ("drag_coefficient", &self.drag_coefficient),
            ("lift_scale", &self.lift_scale),
            ("restitution_e0", &self.restitution_e0),
            ("restitution_e1", &self.restitution_e1),
            ("friction", &self.friction),
        ]
    }

    /// The prior std of the court's constants (e_0, e_1, mu) where the
    /// graph learns them.
    pub fn court_sigma(&self) -> ballrig_estimator::physics::Vec3 {
        let s = |v: &Value| v.sigma.max(MIN_COURT_SIGMA);
        ballrig_estimator::physics::Vec3::new(
            s(&self.restitution_e0),
            s(&self.restitution_e1),
            s(&self.friction),
        )
    }

    /// The estimator's factor-graph model with this ball, `bounce` and
    /// `court` (the rest of `base` kept).
    pub fn model(
        &self,
        bounce: BounceKind,
        court: CourtKind,
        base: ballrig_estimator::fg::system::Model,
    ) -> ballrig_estimator::fg::system::Model {
        ballrig_estimator::fg::system::Model {
            params: self.params(bounce),
            court_sigma: (court == CourtKind::Learned && bounce == BounceKind::Slip)
                .then(|| self.court_sigma()),
            ..base
        }
    }

    /// The estimator's model constants with this ball and `bounce`. The grip
    /// bounce is the published one (its constant e_z, no friction limit);
    /// drag and lift are the file's with either.
    pub fn params(&self, bounce: BounceKind) -> BallParams {
        let base = BallParams::default();
        BallParams {
            c_d: self.drag_coefficient.value,
            lift_scale: self.lift_scale.value,
            bounce: match bounce {
                BounceKind::Grip => Bounce::Grip,
                BounceKind::Slip => Bounce::Slip(SlipBounce {
                    e0: self.restitution_e0.value,
                    e1: self.restitution_e1.value,
                    mu: self.friction.value,
                    smooth: SLIP_SMOOTH,
                }),
            },
            ..base
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_ball_is_the_published_trackers_with_the_grip_bounce() {
        let b = Ball::built_in();
        assert_eq!(b.params(BounceKind::Grip), BallParams::default());
        assert!(b.values().iter().all(|(_, v)| v.source.is_some()));
        let Bounce::Slip(s) = b.params(BounceKind::Slip).bounce else {
            panic!("slip")
        };
        assert_eq!((s.mu, s.e0, s.e1), (0.62, 0.893, 0.01));
        // 0.81 at the ITF court-pace test's normal speed.
        assert!((s.e(8.3) - 0.81).abs() < 1e-3);
    }

    fn refused(edit: impl Fn(&str) -> String) -> String {
        Ball::parse("b.toml", &edit(BUILT_IN))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn a_missing_unknown_or_non_physical_value_is_refused_naming_the_file_and_key() {
        let e = refused(|t| t.replace("[friction]", "[fiction]"));
        assert!(e.starts_with("b.toml: ") && e.contains("fiction"), "{e}");
        let e = refused(|t| t.split("[friction]").next().unwrap().to_owned());
        assert!(
            e.contains("b.toml") && e.contains("missing field `friction`"),
            "{e}"
        );
        for (from, to, key) in [
            ("value = 0.62", "value = 0.0", "friction"),
            ("value = 0.62", "value = -0.2", "friction"),
            ("value = 0.55", "value = 0.0", "drag_coefficient"),
            ("value = 0.55", "value = nan", "drag_coefficient"),
            ("value = 0.893", "value = 1.2", "restitution_e0"),
            ("value = 0.893", "value = 0.0", "restitution_e0"),
            ("value = 0.01", "value = 0.04", "restitution_e1"),
            ("sigma = 0.06", "sigma = -1", "friction"),
            // Upper bounds: physical ranges, and sigmas within them.
            ("value = 0.62", "value = 1e300", "friction"),
            ("value = 0.62", "value = 2.5", "friction"),
            ("value = 0.55", "value = 1e300", "drag_coefficient"),
            ("value = 1.0", "value = 1e300", "lift_scale"),
            ("value = 1.0", "value = 6", "lift_scale"),
            ("sigma = 0.06", "sigma = 1e300", "friction"),
            ("sigma = 0.03", "sigma = 3", "drag_coefficient"),
            ("sigma = 0.1", "sigma = 1e300", "lift_scale"),
            ("sigma = 0.04", "sigma = 1.5", "restitution_e0"),
        ] {
            let e = refused(|t| t.replacen(from, to, 1));
            assert!(
                e.starts_with(&format!("b.toml: key `{key}`: ")),
                "{from} -> {to}: {e}"
            );
        }
        let e = refused(|t| t.replacen("sigma = 0.06", "sigma = 0.06\nunit = \"1\"", 1));
        assert!(e.contains("b.toml") && e.contains("unit"), "{e}");
    }
}
