//! `sensor_msgs/PointCloud2` → [`PointCloud`], generically from the message's own field table
//! (datatype, offset, count, endianness, `point_step`, `row_step`; dense or not).

use super::wire::{PointCloud2Msg, PointFieldMsg};
use crate::cloud::{Field, PointCloud};

/// `sensor_msgs/PointField` datatypes and their sizes.
pub const INT8: u8 = 1;
pub const UINT8: u8 = 2;
pub const INT16: u8 = 3;
pub const UINT16: u8 = 4;
pub const INT32: u8 = 5;
pub const UINT32: u8 = 6;
pub const FLOAT32: u8 = 7;
pub const FLOAT64: u8 = 8;

/// Each datatype's name (as `inspect` prints it) and size in bytes.
const DATATYPES: [(u8, &str, usize); 8] = [
    (INT8, "i8", 1),
    (UINT8, "u8", 1),
    (INT16, "i16", 2),
    (UINT16, "u16", 2),
    (INT32, "i32", 4),
    (UINT32, "u32", 4),
    (FLOAT32, "f32", 4),
    (FLOAT64, "f64", 8),
];

fn datatype_size(datatype: u8) -> Option<usize> {
    DATATYPES.iter().find(|d| d.0 == datatype).map(|d| d.2)
}

/// `f32`, `u16`, …; `?` for a datatype outside the eight.
pub fn datatype_name(datatype: u8) -> &'static str {
    DATATYPES
        .iter()
        .find(|d| d.0 == datatype)
        .map_or("?", |d| d.1)
}

/// The message field names read as each ronet field when the user names none, in order of
/// preference. x, y and z are always `x`, `y`, `z`.
pub const DEFAULT_NAMES: &[(Field, &[&str])] = &[
    (
        Field::Vr,
        &["v_r", "vr", "doppler", "velocity", "radial_velocity", "vel"],
    ),
    (
        Field::VrCompensated,
        &["v_r_compensated", "vr_compensated", "vr_comp"],
    ),
    (
        Field::Rcs,
        &["rcs", "intensity", "snr", "power", "amplitude"],
    ),
    (Field::Time, &["time"]),
];

/// Which message field becomes which ronet field (`--field v_r=doppler` overrides one).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FieldMap {
    /// `(ronet field, message field name)` given by the user; they win over [`DEFAULT_NAMES`].
    pub overrides: Vec<(Field, String)>,
}

impl FieldMap {
    /// Parses `FIELD=NAME` (e.g. `v_r=doppler`).
    pub fn parse_override(text: &str) -> Result<(Field, String), String> {
        let (field, name) = text
            .split_once('=')
            .ok_or_else(|| format!("`{text}`: expected FIELD=NAME, e.g. v_r=doppler"))?;
        let field = Field::parse(field.trim()).map_err(|e| e.to_string())?;
        if matches!(field, Field::X | Field::Y | Field::Z) {
            return Err(format!(
                "`{text}`: x, y and z are always the fields x, y, z"
            ));
        }
        Ok((field, name.trim().to_owned()))
    }

    /// The ronet fields this message offers, `[x, y, z, …]` with the rest in the message's order,
    /// each with the message field it comes from (so a cloud ronet exported reads back with its
    /// own field order). An override naming a field the message lacks is an error.
    pub fn resolve<'m>(
        &self,
        fields: &'m [PointFieldMsg],
    ) -> Result<Vec<(Field, &'m PointFieldMsg)>, String> {
        let find = |name: &str| fields.iter().find(|f| f.name == name);
        let names = || {
            fields
                .iter()
                .map(|f| f.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let mut out = Vec::new();
        for (field, name) in [(Field::X, "x"), (Field::Y, "y"), (Field::Z, "z")] {
            let f = find(name).ok_or_else(|| format!("no `{name}` field (fields: {})", names()))?;
            out.push((field, f));
        }
        for (field, defaults) in DEFAULT_NAMES {
            let chosen = match self.overrides.iter().find(|(f, _)| f == field) {
                Some((_, name)) => Some(find(name).ok_or_else(|| {
                    format!(
                        "--field {}={name}: the cloud has no field `{name}` (fields: {})",
                        field.name(),
                        names()
                    )
                })?),
                None => defaults.iter().find_map(|n| find(n)),
            };
            if let Some(f) = chosen {
                out.push((*field, f));
            }
        }
        out[3..].sort_by_key(|(_, f)| f.offset);
        Ok(out)
    }
}

/// A decoded cloud and how many points were dropped for non-finite coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedCloud {
    pub cloud: PointCloud,
    pub dropped_non_finite: usize,
}

/// Reads the `fields` (from [`FieldMap::resolve`]) of every point. Points whose x, y or z is NaN or
/// infinite are dropped and counted (non-dense clouds mark missing returns that way); any other
/// value that is not finite or beyond what a radar measures ([`Field::max_abs`]) is an error.
pub fn decode_cloud(
    msg: &PointCloud2Msg<'_>,
    fields: &[(Field, &PointFieldMsg)],
) -> Result<DecodedCloud, String> {
    let (height, width) = (msg.height as usize, msg.width as usize);
    // Rows of no points hold nothing to read, however many the header claims.
    let height = if width == 0 { 0 } else { height };
    let (step, row_step) = (msg.point_step as usize, msg.row_step as usize);
    if width > 0 && row_step < width.saturating_mul(step) {
        return Err(format!(
            "row_step {row_step} is smaller than width {width} × point_step {step}"
        ));
    }
    let needed = height.saturating_mul(row_step);
    if msg.data.len() < needed {
        return Err(format!(
            "data holds {} bytes, height {height} × row_step {row_step} needs {needed}",
            msg.data.len()
        ));
    }
    let mut readers = Vec::with_capacity(fields.len());
    for (field, f) in fields {
        let size = datatype_size(f.datatype)
            .ok_or_else(|| format!("field `{}` has unknown datatype {}", f.name, f.datatype))?;
        if f.count == 0 {
            return Err(format!("field `{}` has count 0", f.name));
        }
        if f.offset as usize + size > step {
            return Err(format!(
                "field `{}` (offset {}, {size} bytes) does not fit in point_step {step}",
                f.name, f.offset
            ));
        }
        readers.push((*field, f.offset as usize, f.datatype));
    }
    let big = msg.is_bigendian;
    let mut values = Vec::with_capacity(height * width * fields.len());
    let mut dropped = 0;
    let mut point = vec![0.0f32; fields.len()];
    for row in 0..height {
        let row_bytes = &msg.data[row * row_step..][..width * step];
        for p in row_bytes.chunks_exact(step.max(1)).take(width) {
            for (slot, &(_, offset, datatype)) in point.iter_mut().zip(&readers) {
                *slot = read_value(&p[offset..], datatype, big);
            }
            if point[..3].iter().any(|v| !v.is_finite()) {
                dropped += 1;
                continue;
            }
            let bad = point
                .iter()
                .zip(fields)
                .position(|(&v, (field, _))| !field.admits(v));
            if let Some(i) = bad {
                return Err(format!(
                    "point {} has `{}` = {}, not a finite value within ±{:e}",
                    values.len() / fields.len() + dropped,
                    fields[i].1.name,
                    point[i],
                    fields[i].0.max_abs()
                ));
            }
            values.extend_from_slice(&point);
        }
    }
    let ronet_fields = fields.iter().map(|(f, _)| *f).collect();
    Ok(DecodedCloud {
        cloud: PointCloud::new(ronet_fields, values),
        dropped_non_finite: dropped,
    })
}

fn read_value(bytes: &[u8], datatype: u8, big: bool) -> f32 {
    fn take<const N: usize>(bytes: &[u8], big: bool) -> [u8; N] {
        let mut b = [0u8; N];
        b.copy_from_slice(&bytes[..N]);
        if big {
            b.reverse();
        }
        b
    }
    match datatype {
        INT8 => f32::from(bytes[0] as i8),
        UINT8 => f32::from(bytes[0]),
        INT16 => f32::from(i16::from_le_bytes(take(bytes, big))),
        UINT16 => f32::from(u16::from_le_bytes(take(bytes, big))),
        INT32 => i32::from_le_bytes(take(bytes, big)) as f32,
        UINT32 => u32::from_le_bytes(take(bytes, big)) as f32,
        FLOAT32 => f32::from_le_bytes(take(bytes, big)),
        _ => f64::from_le_bytes(take(bytes, big)) as f32,
    }
}

/// The `PointCloud2` field table and point bytes of a cloud stored as float32 little-endian,
/// packed: what `ronet-data export` writes.
pub fn float32_layout(cloud: &PointCloud) -> (Vec<PointFieldMsg>, Vec<u8>) {
    let fields = cloud
        .fields()
        .iter()
        .enumerate()
        .map(|(i, f)| PointFieldMsg {
            name: f.name().to_owned(),
            offset: 4 * i as u32,
            datatype: FLOAT32,
            count: 1,
        })
        .collect();
    let bytes = cloud
        .values()
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    (fields, bytes)
}
