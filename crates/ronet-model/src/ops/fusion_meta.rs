//! Fusion metadata of the GPU ops (`cube`): the output shapes and dtypes, known before the kernels
//! run; the `#[fusion(meta = …)]` of the [`super::PointOps`] methods name these functions.

use burn::backend::fusion::custom::TensorSpec;
use burn::tensor::{DType, Shape};

/// Index dtype of every index op on CubeCL backends (and of the metadata here).
pub(crate) const INDEX_DTYPE: DType = DType::I32;

pub(crate) fn fps_meta(points: &TensorSpec, m: &usize) -> TensorSpec {
    TensorSpec::new(Shape::new([points.shape[0], *m]), INDEX_DTYPE)
}

pub(crate) fn knn_meta(
    _points: &TensorSpec,
    queries: &TensorSpec,
    k: &usize,
    _exclude_self: &bool,
) -> TensorSpec {
    TensorSpec::new(
        Shape::new([queries.shape[0], queries.shape[1], *k]),
        INDEX_DTYPE,
    )
}

pub(crate) fn ball_query_meta(
    _points: &TensorSpec,
    queries: &TensorSpec,
    _radius: &f32,
    k: &usize,
    _first_in_order: &bool,
) -> TensorSpec {
    TensorSpec::new(
        Shape::new([queries.shape[0], queries.shape[1], *k]),
        INDEX_DTYPE,
    )
}

pub(crate) fn conv_backward_meta(
    x: &TensorSpec,
    weight: &TensorSpec,
    bias: &TensorSpec,
    _grad_out: &TensorSpec,
) -> (TensorSpec, TensorSpec, TensorSpec) {
    (x.clone(), weight.clone(), bias.clone())
}

#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub(crate) fn scan_backward_meta(
    u: &TensorSpec,
    delta: &TensorSpec,
    delta_bias: &TensorSpec,
    a: &TensorSpec,
    b: &TensorSpec,
    c: &TensorSpec,
    d: &TensorSpec,
    z: &TensorSpec,
    _grad_out: &TensorSpec,
) -> (
    TensorSpec,
    TensorSpec,
    TensorSpec,
    TensorSpec,
    TensorSpec,
    TensorSpec,
    TensorSpec,
    TensorSpec,
) {
    (
        u.clone(),
        delta.clone(),
        delta_bias.clone(),
        a.clone(),
        b.clone(),
        c.clone(),
        d.clone(),
        z.clone(),
    )
}

pub(crate) fn norm_meta(
    x: &TensorSpec,
    gamma: &TensorSpec,
    _beta: &TensorSpec,
    _relu: &bool,
) -> (TensorSpec, TensorSpec) {
    let stats = Shape::new([2, gamma.shape[0]]);
    (x.clone(), TensorSpec::new(stats, x.dtype))
}

pub(crate) fn norm_backward_meta(
    x: &TensorSpec,
    _out: &TensorSpec,
    gamma: &TensorSpec,
    _stats: &TensorSpec,
    _grad_out: &TensorSpec,
    _relu: &bool,
) -> (TensorSpec, TensorSpec, TensorSpec) {
    (x.clone(), gamma.clone(), gamma.clone())
}

pub(crate) fn gather_rows_meta(values: &TensorSpec, index: &TensorSpec) -> TensorSpec {
    TensorSpec::new(Shape::new([index.shape[0], values.shape[1]]), values.dtype)
}

pub(crate) fn gather_rows_backward_meta(
    _index: &TensorSpec,
    grad_out: &TensorSpec,
    rows: &usize,
) -> TensorSpec {
    TensorSpec::new(Shape::new([*rows, grad_out.shape[1]]), grad_out.dtype)
}
