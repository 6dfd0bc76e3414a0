//! Pinhole camera intrinsics with the project's resize / crop / flip conventions.
//!
//! Pixel centres sit at integer coordinates. Resizing by `sx` maps `x' = (x + 0.5) sx - 0.5`,
//! so `fx' = sx fx` and `cx' = (cx + 0.5) sx - 0.5`; cropping shifts the principal point;
//! a horizontal flip maps `cx' = W - 1 - cx`. (The `[B,3,3]` tensors of K and K^-1 that
//! the training step uses are `allday_geometry::IntrinsicsTensors`.)

use crate::error::{BaseError, Result};
use nalgebra::{Matrix3, Point2, Point3};

/// Pinhole intrinsics of an image of `width x height` pixels (no skew, no distortion).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Focal length in pixels along x.
    pub fx: f64,
    /// Focal length in pixels along y.
    pub fy: f64,
    /// Principal point x (column), pixels.
    pub cx: f64,
    /// Principal point y (row), pixels.
    pub cy: f64,
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
}

impl Intrinsics {
    /// Intrinsics with validated values: finite, positive focal lengths and image size.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64, width: usize, height: usize) -> Result<Self> {
        if !(fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0) {
            return Err(BaseError::invalid(
                "fx/fy",
                format!("focal lengths must be finite and positive, got {fx}, {fy}"),
            ));
        }
        if !(cx.is_finite() && cy.is_finite()) {
            return Err(BaseError::invalid("cx/cy", format!("principal point must be finite, got {cx}, {cy}")));
        }
        if width == 0 || height == 0 {
            return Err(BaseError::invalid(
                "width/height",
                format!("image size must be positive, got {width}x{height}"),
            ));
        }
        Ok(Intrinsics { fx, fy, cx, cy, width, height })
    }

    /// The intrinsics after resizing the image to `width x height` (factors may differ).
    pub fn resized(&self, width: usize, height: usize) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(BaseError::invalid(
                "width/height",
                format!("resize target must be positive, got {width}x{height}"),
            ));
        }
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        Ok(Intrinsics {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            width,
            height,
        })
    }

    /// The intrinsics of the `width x height` crop whose top-left pixel is `(x0, y0)`.
    pub fn cropped(&self, x0: usize, y0: usize, width: usize, height: usize) -> Result<Self> {
        if width == 0 || height == 0 || x0 + width > self.width || y0 + height > self.height {
            return Err(BaseError::invalid(
                "crop",
                format!("crop {width}x{height} at ({x0}, {y0}) does not fit in {}x{}", self.width, self.height),
            ));
        }
        Ok(Intrinsics { cx: self.cx - x0 as f64, cy: self.cy - y0 as f64, width, height, ..*self })
    }

    /// The intrinsics of the horizontally flipped image.
    pub fn flipped_horizontally(&self) -> Self {
        Intrinsics { cx: self.width as f64 - 1.0 - self.cx, ..*self }
    }

    /// `K` as a 3x3 matrix.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// `K^-1` in closed form.
    pub fn inverse_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(1.0 / self.fx, 0.0, -self.cx / self.fx, 0.0, 1.0 / self.fy, -self.cy / self.fy, 0.0, 0.0, 1.0)
    }

    /// The pixel at which camera point `p` (z forward) images, or `None` behind the camera.
    pub fn project(&self, p: &Point3<f64>) -> Option<Point2<f64>> {
        (p.z > 0.0).then(|| Point2::new(self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// The camera point of pixel `(x, y)` at z-depth `depth`.
    pub fn backproject(&self, x: f64, y: f64, depth: f64) -> Point3<f64> {
        Point3::new((x - self.cx) / self.fx * depth, (y - self.cy) / self.fy * depth, depth)
    }
}
