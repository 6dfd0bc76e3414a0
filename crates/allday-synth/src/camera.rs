//! The default camera: Oxford RobotCar's Bumblebee XB3 wide-left lens, cropped and resized
//! as in the paper.
//!
//! The numbers are those of the dataset SDK's `models/stereo_wide_left.txt` (Maddern et al.,
//! IJRR 2017): the intrinsics of the undistorted 1280x960 image. The paper drops the bottom
//! 20 % of the image (the car's bonnet) and resizes what is left.

use crate::error::Result;
use allday_base::Intrinsics;

/// `fx, fy, cx, cy` of `stereo_wide_left` in pixels of the undistorted 1280x960 image.
pub const STEREO_WIDE_LEFT: [f64; 4] = [983.044006, 983.044006, 643.646973, 493.378998];
/// Width and height of RobotCar's stereo images.
pub const STEREO_IMAGE_SIZE: (usize, usize) = (1280, 960);
/// Rows kept after cropping the bottom 20 % (the bonnet).
pub const CROPPED_HEIGHT: usize = 768;

/// The RobotCar camera after the paper's crop of the bottom 20 %, resized to `width x height`
/// (the aspect ratio may change: x and y scale independently).
pub fn robotcar_intrinsics(width: usize, height: usize) -> Result<Intrinsics> {
    let [fx, fy, cx, cy] = STEREO_WIDE_LEFT;
    let (w, h) = STEREO_IMAGE_SIZE;
    Ok(Intrinsics::new(fx, fy, cx, cy, w, h)?.cropped(0, 0, w, CROPPED_HEIGHT)?.resized(width, height)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crop_then_resize_follows_the_pixel_centre_convention() {
        let k = robotcar_intrinsics(640, 384).unwrap();
        // Half size: fx' = fx / 2, cx' = (cx + 0.5) / 2 - 0.5; the crop keeps cy.
        assert!((k.fx - 983.044006 / 2.0).abs() < 1e-9);
        assert!((k.cx - ((643.646973 + 0.5) / 2.0 - 0.5)).abs() < 1e-9);
        assert!((k.cy - ((493.378998 + 0.5) / 2.0 - 0.5)).abs() < 1e-9);
        let wide = robotcar_intrinsics(192, 96).unwrap();
        assert!((wide.fx - 983.044006 * 0.15).abs() < 1e-9 && (wide.fy - 983.044006 * 0.125).abs() < 1e-9);
    }
}
