//! The TCN's inference: the committed ONNX model run by tract, loaded and
//! optimised once; one window in, a spin prior out.

use super::window::{Window, CHANNELS, WINDOW};
use crate::physics::{Vec3, HZ};
use crate::tracker::SpinPrior;
use std::path::{Path, PathBuf};
use tract_onnx::prelude::*;

/// What the JSON beside the model says about it.
#[derive(Clone, Debug, serde::Deserialize)]
pub struct ModelMeta {
    pub window: usize,
    pub channels: usize,
    /// Per-channel normalisation of the input, applied before the model.
    pub input_mean: [f32; CHANNELS],
    pub input_std: [f32; CHANNELS],
    /// The model's output times this is the spin in Hz, world frame.
    pub output_scale_hz: f32,
    /// Validation RMSE of the spin vector, Hz.
    pub validation_rmse_hz: f64,
    /// Validation RMSE per component (x, y, z of the model's frame), Hz:
    /// the prior's std is the largest (the prior is isotropic, and the
    /// topspin axis carries most of the error).
    #[serde(default)]
    pub validation_rmse_hz_per_component: Option<[f64; 3]>,
    /// The prior's std is the validation RMSE times this: the validation
    /// set's labels are the smoother's, not the spin the flight's model
    /// sees (which decays, and which the model holds constant), so a prior
    /// at the bare RMSE is overconfident. Chosen on held-out sessions.
    #[serde(default = "one")]
    pub prior_sigma_scale: f64,
    /// `shot`: the output is in the shot's frame (x along the ball's
    /// horizontal heading, z up) and is turned into the world by the
    /// heading; `world`: it is in the world frame already.
    #[serde(default = "world")]
    pub output_frame: String,
    /// The heading used when none is known yet (rad, atan2(vy, vx)).
    #[serde(default)]
    pub default_heading_rad: f64,
}

fn world() -> String {
    "world".into()
}

fn one() -> f64 {
    1.0
}

#[derive(Debug, thiserror::Error)]
pub enum TcnError {
    #[error("{path} (the TCN's metadata, the JSON beside its ONNX file): {what}")]
    Meta { path: PathBuf, what: String },
    #[error("{path}: tract could not load the model: {what}")]
    Load { path: PathBuf, what: String },
    #[error("TCN inference failed: {0}")]
    Run(String),
}

type Plan = std::sync::Arc<TypedRunnableModel>;

pub struct SpinTcn {
    plan: Plan,
    pub meta: ModelMeta,
    pub path: PathBuf,
}

/// The JSON beside a model: same stem, `.json`.
pub fn meta_path(model: &Path) -> PathBuf {
    model.with_extension("json")
}

impl SpinTcn {
    /// Loads `path` and the JSON beside it.
    pub fn load(path: &Path) -> Result<Self, TcnError> {
        let mp = meta_path(path);
        let text = std::fs::read_to_string(&mp).map_err(|e| TcnError::Meta {
            path: mp.clone(),
            what: e.to_string(),
        })?;
        let onnx = std::fs::read(path).map_err(|e| TcnError::Load {
            path: path.to_owned(),
            what: e.to_string(),
        })?;
        Self::from_bytes(&onnx, &text, path)
    }

    /// A model from its bytes and its JSON; `path` names it in errors.
    pub fn from_bytes(onnx: &[u8], meta_json: &str, path: &Path) -> Result<Self, TcnError> {
        let mp = meta_path(path);
        let meta: ModelMeta = serde_json::from_str(meta_json).map_err(|e| TcnError::Meta {
            path: mp.clone(),
            what: e.to_string(),
        })?;
        if meta.output_frame != "shot" && meta.output_frame != "world" {
            return Err(TcnError::Meta {
                path: mp,
                what: format!("output_frame `{}`: shot or world", meta.output_frame),
            });
        }
        if meta.window != WINDOW || meta.channels != CHANNELS {
            return Err(TcnError::Meta {
                path: mp,
                what: format!(
                    "model takes {}x{} windows, ballrig builds {CHANNELS}x{WINDOW}",
                    meta.channels, meta.window
                ),
            });
        }
        let positive = |x: f64| x.is_finite() && x > 0.0;
        let sound = positive(meta.validation_rmse_hz)
            && positive(meta.prior_sigma_scale)
            && meta.input_std.iter().all(|s| positive(*s as f64));
        if !sound {
            return Err(TcnError::Meta {
                path: mp,
                what: "validation_rmse_hz, prior_sigma_scale and input_std must be positive".into(),
            });
        }
        let load = |e: TractError| TcnError::Load {
            path: path.to_owned(),
            what: format!("{e:#}"),
        };
        let plan = tract_onnx::onnx()
            .model_for_read(&mut std::io::Cursor::new(onnx))
            .map_err(load)?
            .with_input_fact(0, f32::fact([1, CHANNELS, WINDOW]).into())
            .map_err(load)?
            .into_optimized()
            .map_err(load)?
            .into_runnable()
            .map_err(load)?;
        Ok(Self {
            plan,
            meta,
            path: path.to_owned(),
        })
    }

    /// The model's raw output for a window: spin, Hz, world frame.
    pub fn infer_hz(&self, w: &Window) -> Result<[f32; 3], TcnError> {
        let m = &self.meta;
        let mut data = [0f32; CHANNELS * WINDOW];
        for c in 0..CHANNELS {
            for k in 0..WINDOW {
                data[c * WINDOW + k] = (w[c][k] - m.input_mean[c]) / m.input_std[c];
            }
        }
        let input = Tensor::from_shape(&[1, CHANNELS, WINDOW], &data).map_err(run)?;
        let out = self.plan.run(tvec!(input.into())).map_err(run)?;
        let v = out[0].to_plain_array_view::<f32>().map_err(run)?;
        let v: Vec<f32> = v.iter().copied().collect();
        if v.len() != 3 {
            return Err(TcnError::Run(format!("{} outputs, expected 3", v.len())));
        }
        Ok([
            v[0] * m.output_scale_hz,
            v[1] * m.output_scale_hz,
            v[2] * m.output_scale_hz,
        ])
    }

    /// The prior on W_0: the network's spin (rad/s, world frame; a
    /// shot-frame model's output turned by `heading`, the ball's
    /// atan2(vy, vx), or the model's default heading when it is not known),
    /// and, per component, the largest per-component validation RMSE (or
    /// the vector's over sqrt 3 where the JSON does not give them).
    pub fn prior(&self, w: &Window, heading: Option<f64>) -> Result<SpinPrior, TcnError> {
        let hz = self.infer_hz(w)?;
        let mut mean = Vec3::new(hz[0] as f64, hz[1] as f64, hz[2] as f64) * HZ;
        if self.meta.output_frame == "shot" {
            let (s, c) = heading.unwrap_or(self.meta.default_heading_rad).sin_cos();
            mean = Vec3::new(c * mean.x - s * mean.y, s * mean.x + c * mean.y, mean.z);
        }
        if !mean.iter().all(|x| x.is_finite()) {
            return Err(TcnError::Run("non-finite output".into()));
        }
        let sigma_hz = match self.meta.validation_rmse_hz_per_component {
            Some(c) => c[0].max(c[1]).max(c[2]),
            None => self.meta.validation_rmse_hz / 3f64.sqrt(),
        };
        Ok(SpinPrior {
            mean,
            sigma: sigma_hz * self.meta.prior_sigma_scale * HZ,
        })
    }
}

fn run(e: TractError) -> TcnError {
    TcnError::Run(format!("{e:#}"))
}
