//! One RGB-D (or RGB) observation, already decoded: what the passes consume.

use crate::{Error, Intrinsics, LiftMode, Pose, Result};

/// Per-pixel semantics of a frame.
#[derive(Clone, Debug, PartialEq)]
pub enum Semantics {
    /// Geometry only: every surface hit is "occupied, class unknown".
    None,
    /// One class id per pixel, row-major. Ids 1..=K are classes; 0 (void, unlabelled)
    /// and ids above K still mark the voxel occupied, as "class unknown".
    Labels(Vec<u16>),
    /// Class probabilities of classes 1..=K per pixel, pixel-major (`[pixel * K + k]`):
    /// a 2D network's softmax. Splatted as soft evidence.
    Probs(Vec<f32>),
    /// External feature maps of any width D per pixel, pixel-major: the mapper then
    /// fuses D feature channels and a head in the weights maps them to classes.
    Features { dim: u32, data: Vec<f32> },
}

impl Semantics {
    /// The code the passes switch on (`SEM_*` in prelude.wgsl).
    pub fn code(&self) -> u32 {
        match self {
            Semantics::None => 0,
            Semantics::Labels(_) => 1,
            Semantics::Probs(_) => 2,
            Semantics::Features { .. } => 3,
        }
    }

    /// Values per pixel of `Probs` / `Features` (0 for the others).
    pub fn values_per_pixel(&self, pixels: usize) -> usize {
        match self {
            Semantics::Probs(p) => p.len() / pixels.max(1),
            Semantics::Features { dim, .. } => *dim as usize,
            _ => 0,
        }
    }
}

/// A colour image with its own intrinsics (ScanNet's colour camera is 1296 x 968 beside
/// a 640 x 480 depth camera). The passes do not read it yet; readers decode it so a
/// broken image is caught with the frame, and exports use it.
#[derive(Clone, Debug, PartialEq)]
pub struct ColorImage {
    pub width: u32,
    pub height: u32,
    pub intrinsics: Intrinsics,
    /// Depth camera to colour camera (rigid; identity where colour is registered to
    /// depth, as 7-Scenes is used and most ScanNet exports are).
    pub color_from_depth: Pose,
    /// RGB, 3 bytes per pixel, row-major.
    pub rgb: Vec<u8>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    /// Of the depth image (labels are expected at the depth resolution).
    pub intrinsics: Intrinsics,
    /// Camera-to-world `T_wc`, OpenCV camera.
    pub camera_to_world: Pose,
    /// Metres, row-major. None for RGB-only frames (ray lift).
    pub depth: Option<Vec<f32>>,
    pub semantics: Semantics,
    pub color: Option<ColorImage>,
}

impl Frame {
    pub fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Refuse what must never be fused: a lost-tracking pose (ScanNet writes `-inf`),
    /// buffers of the wrong size, non-positive focal lengths, and what the lift cannot
    /// use (no depth for the depth lift, no labels for the ray lift, which has no
    /// geometry of its own).
    pub fn validate(&self, lift: LiftMode) -> Result<()> {
        let n = self.pixel_count();
        if n == 0 {
            return Err(Error::InvalidFrame("image is 0 pixels".into()));
        }
        if !self.camera_to_world.is_finite() {
            return Err(Error::InvalidFrame("pose has a non-finite entry (lost tracking)".into()));
        }
        let k = &self.intrinsics;
        if !(k.fx > 0.0 && k.fy > 0.0 && k.cx.is_finite() && k.cy.is_finite() && k.fx.is_finite() && k.fy.is_finite()) {
            return Err(Error::InvalidFrame(format!("intrinsics {k:?} are not a valid pinhole camera")));
        }
        match (lift, &self.depth, &self.semantics) {
            (LiftMode::Depth, None, _) => return Err(Error::InvalidFrame("the depth lift needs a depth image".into())),
            (LiftMode::Ray, _, Semantics::None) => return Err(Error::InvalidFrame("the ray lift needs labels".into())),
            _ => {}
        }
        if let Some(d) = &self.depth {
            if d.len() != n {
                return Err(Error::InvalidFrame(format!("depth has {} values for {}x{} pixels", d.len(), self.width, self.height)));
            }
        }
        let values = match &self.semantics {
            Semantics::Labels(l) if l.len() != n => {
                return Err(Error::InvalidFrame(format!("labels have {} values for {}x{} pixels", l.len(), self.width, self.height)))
            }
            Semantics::Probs(p) if p.is_empty() || p.len() % n != 0 => {
                return Err(Error::InvalidFrame(format!("{} probabilities are not K per pixel of {}x{}", p.len(), self.width, self.height)))
            }
            Semantics::Features { dim, data } if *dim == 0 || data.len() != n * *dim as usize => {
                return Err(Error::InvalidFrame(format!("{} feature values are not {dim} per pixel of {}x{}", data.len(), self.width, self.height)))
            }
            Semantics::Probs(v) | Semantics::Features { data: v, .. } => v.as_slice(),
            _ => &[],
        };
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(Error::InvalidFrame(format!("per-pixel value {i} is {}", values[i])));
        }
        Ok(())
    }

    /// Depth as the passes read it: invalid pixels (0, negative, non-finite, beyond
    /// `depth_max`) become 0, so shaders never have to reason about NaN.
    pub fn sanitized_depth(&self, depth_max: f32) -> Vec<f32> {
        match &self.depth {
            Some(d) => d.iter().map(|&z| if z.is_finite() && z > 0.0 && z <= depth_max { z } else { 0.0 }).collect(),
            None => vec![0.0; self.pixel_count()],
        }
    }

    /// Labels as the passes read them (u32 per pixel, 0 where there are none).
    pub fn label_ids(&self) -> Vec<u32> {
        match &self.semantics {
            Semantics::Labels(l) => l.iter().map(|&v| v as u32).collect(),
            _ => vec![0; self.pixel_count()],
        }
    }

    /// Probabilities or features as the passes read them (one 0 when there are none,
    /// so a buffer can still be bound).
    pub fn pixel_values(&self) -> &[f32] {
        match &self.semantics {
            Semantics::Probs(v) | Semantics::Features { data: v, .. } => v,
            _ => &[0.0],
        }
    }
}
