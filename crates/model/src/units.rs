//! Unit conversion at the user's surface. Inside truepose lengths are millimetres and angles are
//! radians; files, CLI and reports use millimetres and degrees.

/// Degrees to radians.
#[inline]
pub fn deg(v: f64) -> f64 {
    v.to_radians()
}

/// Radians to degrees.
#[inline]
pub fn to_deg(v: f64) -> f64 {
    v.to_degrees()
}
