//! Radar point clouds: a field list and row-major float32 values, plus the `.bin` reader/writer.

use std::fmt;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};

/// One named per-point value. VoD stores all seven, in this order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Field {
    X,
    Y,
    Z,
    /// Radar cross-section in dBsm.
    Rcs,
    /// Raw (relative) radial velocity in m/s; negative means approaching.
    #[serde(rename = "v_r")]
    Vr,
    /// Radial velocity with the ego motion removed, in m/s.
    #[serde(rename = "v_r_compensated")]
    VrCompensated,
    /// Scan index (0 = current scan).
    Time,
}

impl Field {
    /// The seven fields of a VoD radar `.bin`, in file order.
    pub const VOD: [Field; 7] = [
        Field::X,
        Field::Y,
        Field::Z,
        Field::Rcs,
        Field::Vr,
        Field::VrCompensated,
        Field::Time,
    ];

    /// A velocity, which runs backwards with time (a reversed clip negates it).
    pub fn is_velocity(self) -> bool {
        matches!(self, Field::Vr | Field::VrCompensated)
    }

    pub fn name(self) -> &'static str {
        match self {
            Field::X => "x",
            Field::Y => "y",
            Field::Z => "z",
            Field::Rcs => "rcs",
            Field::Vr => "v_r",
            Field::VrCompensated => "v_r_compensated",
            Field::Time => "time",
        }
    }

    /// The largest magnitude a reader accepts: 10 km for a coordinate (25 times the range of any
    /// automotive radar; beyond it the networks' float32 squared distances lose their metres), and
    /// 1000 for a velocity (m/s), an RCS (dBsm) or a scan index. A larger value is a corrupt file,
    /// refused where it is read rather than turned into NaN poses or a failing kNN later.
    pub fn max_abs(self) -> f32 {
        match self {
            Field::X | Field::Y | Field::Z => 1.0e4,
            Field::Rcs | Field::Vr | Field::VrCompensated | Field::Time => 1.0e3,
        }
    }

    /// Whether a reader accepts `v` for this field: finite and within ±[`Field::max_abs`]. Every
    /// reader of points checks it (frame files, bags, the `.npy` inputs of `ronet-model forward`).
    pub fn admits(self, v: f32) -> bool {
        v.is_finite() && v.abs() <= self.max_abs()
    }

    pub fn parse(name: &str) -> Result<Field> {
        Field::VOD
            .into_iter()
            .find(|f| f.name() == name)
            .ok_or_else(|| DataError::UnknownField {
                name: name.to_owned(),
            })
    }
}

impl fmt::Display for Field {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Field names joined by ", " for messages.
pub fn field_list(fields: &[Field]) -> String {
    fields
        .iter()
        .map(|f| f.name())
        .collect::<Vec<_>>()
        .join(", ")
}

/// A radar scan: `len() × fields.len()` float32 values, one point after another.
///
/// The first three fields are always x, y, z (metres, radar frame: x forward, y left, z up).
#[derive(Debug, Clone, PartialEq)]
pub struct PointCloud {
    fields: Vec<Field>,
    values: Vec<f32>,
}

impl PointCloud {
    /// Builds a cloud; `values.len()` must be a multiple of `fields.len()` and fields start with x, y, z.
    pub fn new(fields: Vec<Field>, values: Vec<f32>) -> Self {
        assert!(
            fields.starts_with(&[Field::X, Field::Y, Field::Z]),
            "a point cloud's fields must start with x, y, z (got [{}])",
            field_list(&fields)
        );
        assert_eq!(
            values.len() % fields.len(),
            0,
            "values are not whole points"
        );
        Self { fields, values }
    }

    pub fn empty(fields: Vec<Field>) -> Self {
        Self::new(fields, Vec::new())
    }

    pub fn fields(&self) -> &[Field] {
        &self.fields
    }

    pub fn stride(&self) -> usize {
        self.fields.len()
    }

    pub fn len(&self) -> usize {
        self.values.len() / self.stride()
    }

    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    pub fn values(&self) -> &[f32] {
        &self.values
    }

    /// All values of point `i`, in field order.
    pub fn point(&self, i: usize) -> &[f32] {
        let s = self.stride();
        &self.values[i * s..(i + 1) * s]
    }

    pub fn xyz(&self, i: usize) -> [f32; 3] {
        let p = self.point(i);
        [p[0], p[1], p[2]]
    }

    /// Column index of `field`, if the cloud has it.
    pub fn column(&self, field: Field) -> Option<usize> {
        self.fields.iter().position(|&f| f == field)
    }

    /// All xyz positions.
    pub fn positions(&self) -> Vec<[f32; 3]> {
        (0..self.len()).map(|i| self.xyz(i)).collect()
    }

    /// Keeps the points for which `keep(point values)` is true, in order.
    pub fn retain(&self, mut keep: impl FnMut(&[f32]) -> bool) -> PointCloud {
        let values = self
            .values
            .chunks_exact(self.stride())
            .filter(|p| keep(p))
            .flatten()
            .copied()
            .collect();
        PointCloud {
            fields: self.fields.clone(),
            values,
        }
    }

    /// Reads a little-endian float32 `.bin` with `fields.len()` values per point.
    pub fn read_bin(path: &Path, fields: &[Field]) -> Result<PointCloud> {
        let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
        Self::from_bin_bytes(path, &bytes, fields)
    }

    /// Parses `.bin` bytes (see [`PointCloud::read_bin`]); `path` only names the source in errors.
    pub fn from_bin_bytes(path: &Path, bytes: &[u8], fields: &[Field]) -> Result<PointCloud> {
        let point_bytes = 4 * fields.len();
        if !bytes.len().is_multiple_of(point_bytes) {
            return Err(DataError::MalformedRadarFile {
                path: path.to_owned(),
                len_bytes: bytes.len() as u64,
                point_bytes,
                fields: fields.len(),
            });
        }
        let values: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let bad = values
            .iter()
            .zip(fields.iter().cycle())
            .position(|(&v, field)| !field.admits(v));
        if let Some(i) = bad {
            let (point, field, value) = (i / fields.len(), fields[i % fields.len()], values[i]);
            return Err(if value.is_finite() {
                DataError::PointOutOfRange {
                    path: path.to_owned(),
                    point,
                    field: field.name(),
                    value,
                    limit: field.max_abs(),
                }
            } else {
                DataError::NonFinitePoint {
                    path: path.to_owned(),
                    point,
                    field: field.name(),
                    value,
                }
            });
        }
        Ok(PointCloud::new(fields.to_vec(), values))
    }

    /// The cloud as little-endian float32 bytes, the inverse of [`PointCloud::from_bin_bytes`].
    pub fn to_bin_bytes(&self) -> Vec<u8> {
        self.values.iter().flat_map(|v| v.to_le_bytes()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Configs and checkpoints store fields by these names: serde's must be `name()`.
    #[test]
    fn serialised_names_are_the_field_names() {
        for field in Field::VOD {
            let text = serde_json::to_string(&field).unwrap();
            assert_eq!(text, format!("\"{}\"", field.name()));
            assert_eq!(serde_json::from_str::<Field>(&text).unwrap(), field);
        }
    }

    #[test]
    fn bin_round_trips() {
        let cloud = PointCloud::new(
            Field::VOD.to_vec(),
            (0..14).map(|v| v as f32 * 0.5).collect(),
        );
        let bytes = cloud.to_bin_bytes();
        assert_eq!(bytes.len(), 56);
        let back = PointCloud::from_bin_bytes(Path::new("x.bin"), &bytes, &Field::VOD).unwrap();
        assert_eq!(back, cloud);
        assert_eq!(back.len(), 2);
        assert_eq!(back.xyz(1), [3.5, 4.0, 4.5]);
    }

    #[test]
    fn rejects_size_not_multiple_of_point() {
        let err = PointCloud::from_bin_bytes(Path::new("f/00001.bin"), &[0u8; 30], &Field::VOD)
            .unwrap_err();
        let msg = err.to_string();
        assert!(
            matches!(err, DataError::MalformedRadarFile { len_bytes: 30, .. }),
            "{msg}"
        );
        assert!(
            msg.contains("f/00001.bin") && msg.contains("multiple of 28"),
            "{msg}"
        );
    }

    #[test]
    fn rejects_non_finite_value_naming_the_point() {
        let mut values = [1.0f32; 21];
        values[7 + 4] = f32::NAN; // point 1, v_r
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let err = PointCloud::from_bin_bytes(Path::new("a.bin"), &bytes, &Field::VOD).unwrap_err();
        assert!(
            matches!(
                err,
                DataError::NonFinitePoint {
                    point: 1,
                    field: "v_r",
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains("point 1"), "{err}");
    }

    /// One point at x = 1e20 made kNN panic, at 1e19 the poses NaN.
    #[test]
    fn refuses_a_huge_finite_coordinate_naming_the_point() {
        for (column, value, field) in [(0, 1e20f32, "x"), (1, -1e19, "y"), (4, 5e3, "v_r")] {
            let mut values = [1.0f32; 21];
            values[14 + column] = value; // point 2
            let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
            let err =
                PointCloud::from_bin_bytes(Path::new("b.bin"), &bytes, &Field::VOD).unwrap_err();
            assert!(
                matches!(err, DataError::PointOutOfRange { point: 2, field: f, .. } if f == field),
                "{err}"
            );
            let msg = err.to_string();
            assert!(msg.contains("b.bin") && msg.contains("point 2"), "{msg}");
        }
        // The largest accepted values still read.
        let mut values = [0.0f32; 7];
        values[0] = 1.0e4;
        values[4] = -1.0e3;
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        assert!(PointCloud::from_bin_bytes(Path::new("c.bin"), &bytes, &Field::VOD).is_ok());
    }

    #[test]
    fn field_names_parse_back() {
        for f in Field::VOD {
            assert_eq!(Field::parse(f.name()).unwrap(), f);
        }
        assert!(Field::parse("doppler").is_err());
    }
}
