//! `.npy` arrays (NumPy's format, through the `npyz` crate): the parity fixture's inputs and
//! activations, and what `ronet-model forward` writes.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use burn::prelude::*;
use npyz::WriterBuilder;
use ronet_data::Field;

/// A float array read from a `.npy`: C-order values and the shape.
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    pub shape: Vec<usize>,
    pub values: Vec<f32>,
}

/// A file that is not a float `.npy`, named.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct NpyError {
    pub path: PathBuf,
    pub message: String,
}

impl Array {
    /// Reads a float32 or float64 `.npy` (C order).
    pub fn read(path: &Path) -> Result<Array, NpyError> {
        let err = |message: String| NpyError {
            path: path.into(),
            message,
        };
        let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
        let file = npyz::NpyFile::new(&bytes[..]).map_err(|e| err(format!("not a .npy: {e}")))?;
        let fortran = file.order() == npyz::Order::Fortran;
        let shape: Vec<usize> = file.shape().iter().map(|&d| d as usize).collect();
        let descr = file.dtype().descr().trim_matches('\'').to_string();
        let values = match descr.as_str() {
            "<f4" => file.into_vec::<f32>(),
            "<f8" => file
                .into_vec::<f64>()
                .map(|v| v.into_iter().map(|x| x as f32).collect()),
            other => return Err(err(format!("dtype {other}, expected float32 (<f4)"))),
        }
        .map_err(|e| err(format!("truncated or corrupt data: {e}")))?;
        let values = if fortran {
            c_order_from_fortran(&values, &shape)
        } else {
            values
        };
        Ok(Array { shape, values })
    }

    /// The array as a tensor of rank `D` (its shape must have D axes).
    pub fn tensor<const D: usize>(&self, device: &Device) -> Tensor<D> {
        assert_eq!(self.shape.len(), D, "array of shape {:?}", self.shape);
        Tensor::from_data(
            TensorData::new(self.values.clone(), self.shape.clone()),
            device,
        )
    }
}

/// Column-major `values` of `shape` in row-major order.
fn c_order_from_fortran(values: &[f32], shape: &[usize]) -> Vec<f32> {
    let mut out = vec![0.0; values.len()];
    let mut index = vec![0usize; shape.len()];
    for value in out.iter_mut() {
        // `index` runs through the array in C order; its Fortran offset is the first axis fastest.
        let mut offset = 0;
        for (i, d) in index.iter().zip(shape).rev() {
            offset = offset * d + i;
        }
        *value = values[offset];
        for axis in (0..shape.len()).rev() {
            index[axis] += 1;
            if index[axis] < shape[axis] {
                break;
            }
            index[axis] = 0;
        }
    }
    out
}

/// `frames` frames given channel-first `[frames, C, N]` (the authors' layout) as ronet's
/// `[frames, N, C]`: the shape checked, and each channel's values within the range of its field, as
/// the radar readers check them.
pub fn read_channels_first(
    path: &Path,
    frames: usize,
    fields: &[Field],
    n: usize,
    device: &Device,
) -> Result<Tensor<3>, NpyError> {
    let err = |message: String| NpyError {
        path: path.into(),
        message,
    };
    let array = Array::read(path)?;
    let expected = [frames, fields.len(), n];
    if array.shape != expected {
        return Err(err(format!(
            "shape {:?}, expected {expected:?} (channel-first, the model's {n} points)",
            array.shape
        )));
    }
    for (row, values) in array.values.chunks(n).enumerate() {
        let (frame, c) = (row / fields.len(), row % fields.len());
        let field = fields[c];
        if let Some(point) = values.iter().position(|&v| !field.admits(v)) {
            let which = if frames > 1 {
                format!("frame {frame}, ")
            } else {
                String::new()
            };
            return Err(err(format!(
                "{which}channel {c} ({}) of point {point} is {}, not a finite value within ±{:e}",
                field.name(),
                values[point],
                field.max_abs()
            )));
        }
    }
    Ok(array.tensor::<3>(device).swap_dims(1, 2))
}

/// The `.npy` bytes of a float32 array.
pub fn to_bytes(shape: &[usize], values: &[f32]) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    let shape: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
    let mut writer = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&shape)
        .writer(&mut out)
        .begin_nd()
        .expect("writing to memory");
    writer
        .extend(values.iter().copied())
        .expect("writing to memory");
    writer.finish().expect("writing to memory");
    out.into_inner()
}

/// A tensor's values as float32 `.npy` bytes.
pub fn tensor_bytes<const D: usize>(tensor: Tensor<D>) -> Vec<u8> {
    let shape = tensor.dims().to_vec();
    let values = tensor
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("float tensor");
    to_bytes(&shape, &values)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fortran_order_is_read_in_c_order() {
        // [[1, 2, 3], [4, 5, 6]] stored column-major.
        assert_eq!(
            c_order_from_fortran(&[1.0, 4.0, 2.0, 5.0, 3.0, 6.0], &[2, 3]),
            vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
        );
    }

    #[test]
    fn round_trips_and_names_a_bad_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.npy");
        std::fs::write(&path, to_bytes(&[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0])).unwrap();
        let a = Array::read(&path).unwrap();
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(a.values, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 4]).unwrap();
        let err = Array::read(&path).unwrap_err().to_string();
        assert!(err.contains("a.npy"), "{err}");
        std::fs::write(&path, b"not numpy").unwrap();
        assert!(Array::read(&path).is_err());
    }
}
