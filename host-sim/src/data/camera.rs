//! Camera intrinsics on the host: the calibration file written beside each sequence,
//! the `--camera` option, and the published presets.
//!
//! # Calibration file (`camera.txt`)
//! Plain text, one `key value...` pair a line, `#` starts a comment:
//! ```text
//! # host-sim camera calibration v1
//! width 320
//! height 240
//! fx 240.6
//! fy 240.0
//! cx 159.5
//! cy 119.5
//! distortion 0 0 0 0 0      # optional: k1 k2 p1 p2 k3 (radial-tangential)
//! depth_scale 5000          # optional: depth PNG value per metre (default 5000)
//! ```
//! Unknown keys are an error, so a typo never silently falls back to a default.

use crate::{Error, Result};
use std::path::Path;

/// File name of the calibration file inside a sequence folder.
pub const CALIBRATION_FILE: &str = "camera.txt";

/// Pinhole intrinsics with optional radial-tangential distortion, in pixels of the stored images.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Focal length along u (pixels).
    pub fx: f64,
    /// Focal length along v (pixels). Negative for the ICL-NUIM/ETHL synthetic camera.
    pub fy: f64,
    /// Principal point u (pixels).
    pub cx: f64,
    /// Principal point v (pixels).
    pub cy: f64,
    /// `k1 k2 p1 p2 k3`, or `None` for undistorted images.
    pub distortion: Option<[f64; 5]>,
    /// Image size the intrinsics belong to, when known.
    pub size: Option<(u32, u32)>,
    /// Depth PNG value per metre (TUM: 5000).
    pub depth_scale: f64,
}

impl Camera {
    /// Undistorted pinhole intrinsics with the TUM depth scale.
    pub fn pinhole(fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Camera {
            fx,
            fy,
            cx,
            cy,
            distortion: None,
            size: None,
            depth_scale: 5000.0,
        }
    }

    /// The camera of images without calibration: without distortion, resizing and cropping
    /// do not depend on the intrinsics, so any pinhole stands in.
    pub fn uncalibrated() -> Self {
        Camera::pinhole(1.0, 1.0, 0.0, 0.0)
    }

    /// A named preset: the published TUM RGB-D calibrations and the ETHL cameras (640 x 480).
    pub fn preset(name: &str) -> Option<Camera> {
        let (fx, fy, cx, cy, d) = match name {
            "tum-fr1" => (
                517.3,
                516.5,
                318.6,
                255.3,
                Some([0.2624, -0.9531, -0.0054, 0.0026, 1.1633]),
            ),
            "tum-fr2" => (
                520.9,
                521.0,
                325.1,
                249.7,
                Some([0.2312, -0.7849, -0.0033, -0.0001, 0.9172]),
            ),
            "tum-fr3" => (535.4, 539.2, 320.1, 247.6, None),
            "ethl-syn" => (481.20, -480.00, 319.50, 239.50, None),
            "ethl-real" => (538.7, 540.7, 319.2, 233.6, None),
            _ => return None,
        };
        Some(Camera {
            distortion: d,
            size: Some((640, 480)),
            ..Camera::pinhole(fx, fy, cx, cy)
        })
    }

    /// Parses the `--camera` option: a preset name or `fx,fy,cx,cy[,k1,k2,p1,p2,k3]`.
    ///
    /// # Errors
    /// [`Error::Usage`] naming the option value and what is wrong with it.
    pub fn parse_option(text: &str) -> Result<Camera> {
        if let Some(c) = Camera::preset(text) {
            return Ok(c);
        }
        let nums: std::result::Result<Vec<f64>, _> =
            text.split(',').map(|s| s.trim().parse::<f64>()).collect();
        let bad = || {
            Error::Usage(format!(
                "--camera {text:?}: expected a preset (tum-fr1, tum-fr2, tum-fr3, ethl-syn, ethl-real) \
                 or fx,fy,cx,cy[,k1,k2,p1,p2,k3]"
            ))
        };
        let nums = nums.map_err(|_| bad())?;
        if (nums.len() != 4 && nums.len() != 9) || nums.iter().any(|v| !v.is_finite()) {
            return Err(bad());
        }
        let mut c = Camera::pinhole(nums[0], nums[1], nums[2], nums[3]);
        if nums[0] == 0.0 || nums[1] == 0.0 {
            return Err(Error::Usage(format!(
                "--camera {text:?}: focal lengths must be non-zero"
            )));
        }
        if nums.len() == 9 {
            c.distortion = Some([nums[4], nums[5], nums[6], nums[7], nums[8]]);
        }
        Ok(c)
    }

    /// Checks that an image of `size` (read from `image`) fits the image size these
    /// intrinsics belong to, when it is known; `source` names where they came from.
    ///
    /// # Errors
    /// A format error naming `image`.
    pub fn check_image_size(&self, size: (usize, usize), image: &Path, source: &str) -> Result<()> {
        match self.size {
            Some((w, h)) if (w as usize, h as usize) != size => Err(Error::format(
                image,
                None,
                format!(
                    "image is {}x{}, but {source} are for {w}x{h} images",
                    size.0, size.1
                ),
            )),
            _ => Ok(()),
        }
    }

    /// True when there is a non-zero distortion model.
    pub fn is_distorted(&self) -> bool {
        self.distortion.is_some_and(|d| d.iter().any(|&v| v != 0.0))
    }

    /// Reads a calibration file.
    ///
    /// # Errors
    /// I/O errors, and format errors naming the file and line.
    pub fn read(path: &Path) -> Result<Camera> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let mut fields: [Option<f64>; 4] = [None; 4];
        let mut width = None;
        let mut height = None;
        let mut c = Camera::pinhole(0.0, 0.0, 0.0, 0.0);
        for (i, raw) in text.lines().enumerate() {
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let lineno = Some(i + 1);
            let mut parts = line.split_whitespace();
            let key = parts.next().unwrap_or("");
            let vals: std::result::Result<Vec<f64>, _> = parts.map(str::parse::<f64>).collect();
            let vals = vals.map_err(|_| {
                Error::format(path, lineno, format!("{key}: values must be numbers"))
            })?;
            if vals.iter().any(|v| !v.is_finite()) {
                return Err(Error::format(
                    path,
                    lineno,
                    format!("{key}: values must be finite"),
                ));
            }
            let one = |name: &str| -> Result<f64> {
                match vals.as_slice() {
                    [v] => Ok(*v),
                    _ => Err(Error::format(
                        path,
                        lineno,
                        format!("{name} takes exactly one value"),
                    )),
                }
            };
            match key {
                "fx" => fields[0] = Some(one(key)?),
                "fy" => fields[1] = Some(one(key)?),
                "cx" => fields[2] = Some(one(key)?),
                "cy" => fields[3] = Some(one(key)?),
                "width" | "height" => {
                    let v = one(key)?;
                    if v < 1.0 || v.fract() != 0.0 || v > 65535.0 {
                        return Err(Error::format(
                            path,
                            lineno,
                            format!("{key} must be a positive integer"),
                        ));
                    }
                    if key == "width" {
                        width = Some(v as u32);
                    } else {
                        height = Some(v as u32);
                    }
                }
                "distortion" => match vals.as_slice() {
                    [a, b, p, q, k] => c.distortion = Some([*a, *b, *p, *q, *k]),
                    _ => {
                        return Err(Error::format(
                            path,
                            lineno,
                            "distortion takes 5 values: k1 k2 p1 p2 k3",
                        ))
                    }
                },
                "depth_scale" => {
                    let v = one(key)?;
                    if v <= 0.0 {
                        return Err(Error::format(path, lineno, "depth_scale must be positive"));
                    }
                    c.depth_scale = v;
                }
                _ => return Err(Error::format(path, lineno, format!("unknown key {key:?}"))),
            }
        }
        let names = ["fx", "fy", "cx", "cy"];
        for (v, name) in fields.iter().zip(names) {
            if v.is_none() {
                return Err(Error::format(path, None, format!("missing {name}")));
            }
        }
        c.fx = fields[0].unwrap_or_default();
        c.fy = fields[1].unwrap_or_default();
        c.cx = fields[2].unwrap_or_default();
        c.cy = fields[3].unwrap_or_default();
        if c.fx == 0.0 || c.fy == 0.0 {
            return Err(Error::format(path, None, "focal lengths must be non-zero"));
        }
        c.size = match (width, height) {
            (Some(w), Some(h)) => Some((w, h)),
            (None, None) => None,
            _ => {
                return Err(Error::format(
                    path,
                    None,
                    "width and height must be given together",
                ))
            }
        };
        Ok(c)
    }

    /// Writes a calibration file (see the module docs for the format).
    ///
    /// # Errors
    /// I/O errors naming the file.
    pub fn write(&self, path: &Path) -> Result<()> {
        let mut s = String::from("# host-sim camera calibration v1\n");
        if let Some((w, h)) = self.size {
            s += &format!("width {w}\nheight {h}\n");
        }
        s += &format!(
            "fx {}\nfy {}\ncx {}\ncy {}\n",
            self.fx, self.fy, self.cx, self.cy
        );
        if let Some(d) = self.distortion {
            s += &format!("distortion {} {} {} {} {}\n", d[0], d[1], d[2], d[3], d[4]);
        }
        s += &format!("depth_scale {}\n", self.depth_scale);
        std::fs::write(path, s).map_err(|e| Error::io(path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn option_parses_presets_and_numbers() {
        let c = Camera::parse_option("tum-fr1").unwrap();
        assert_eq!(c.fx, 517.3);
        assert!(c.is_distorted());
        let c = Camera::parse_option("100,101,50.5,40.5").unwrap();
        assert_eq!((c.fx, c.fy, c.cx, c.cy), (100.0, 101.0, 50.5, 40.5));
        assert!(!c.is_distorted());
        let c = Camera::parse_option("1,2,3,4,0.1,0.2,0.3,0.4,0.5").unwrap();
        assert_eq!(c.distortion, Some([0.1, 0.2, 0.3, 0.4, 0.5]));
        for bad in [
            "",
            "1,2,3",
            "a,b,c,d",
            "1,2,3,4,5",
            "0,1,2,3",
            "tum-fr9",
            "1,2,nan,4",
        ] {
            assert!(Camera::parse_option(bad).is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn file_round_trips_and_rejects_bad_lines() {
        let dir = std::env::temp_dir().join(format!("host-sim-cam-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(CALIBRATION_FILE);
        let mut c = Camera::preset("tum-fr1").unwrap();
        c.depth_scale = 1000.0;
        c.write(&path).unwrap();
        assert_eq!(Camera::read(&path).unwrap(), c);

        std::fs::write(&path, "fx 1\nfy 1\ncx 1\ncy one\n").unwrap();
        let e = Camera::read(&path).unwrap_err().to_string();
        assert!(e.contains("camera.txt:4"), "{e}");
        std::fs::write(&path, "fx 1\nfy 1\ncx 1\n").unwrap();
        assert!(Camera::read(&path)
            .unwrap_err()
            .to_string()
            .contains("missing cy"));
        std::fs::write(&path, "fx 1\nfy 1\ncx 1\ncy 1\nfocal 3\n").unwrap();
        assert!(Camera::read(&path)
            .unwrap_err()
            .to_string()
            .contains("unknown key"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
