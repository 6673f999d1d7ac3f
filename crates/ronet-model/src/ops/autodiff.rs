//! [`PointOps`] on autodiff devices: the index ops run on the inner backend (indices carry no
//! gradient); the selective scan, the causal convolution, the batch norm, the LeakyReLU and the row
//! gather record a node whose backward is their `*_backward` method — for the scan one reverse
//! scan, so the cost stays linear in the sequence length.

use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::{base::Checkpointer, strategy::CheckpointStrategy};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::{FloatTensor, IntTensor};
use burn::backend::{Autodiff, AutodiffBackend, TensorMetadata};

use super::PointOps;

impl<B: PointOps, C: CheckpointStrategy> PointOps for Autodiff<B, C> {
    fn farthest_point_sample(points: FloatTensor<Self>, m: usize) -> IntTensor<Self> {
        B::farthest_point_sample(points.into_parts().0, m)
    }

    fn knn(
        points: FloatTensor<Self>,
        queries: FloatTensor<Self>,
        k: usize,
        exclude_self: bool,
    ) -> IntTensor<Self> {
        B::knn(
            points.into_parts().0,
            queries.into_parts().0,
            k,
            exclude_self,
        )
    }

    fn ball_query(
        points: FloatTensor<Self>,
        queries: FloatTensor<Self>,
        radius: f32,
        k: usize,
        first_in_order: bool,
    ) -> IntTensor<Self> {
        B::ball_query(
            points.into_parts().0,
            queries.into_parts().0,
            radius,
            k,
            first_in_order,
        )
    }

    fn causal_conv_silu(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let nodes = [&x, &weight, &bias].map(|t| t.node());
        let inputs = [x, weight, bias].map(|t| t.into_parts().0);
        let forward = |[x, w, b]: [FloatTensor<B>; 3]| B::causal_conv_silu(x, w, b);
        match CausalConvBackward
            .prepare::<C>(nodes)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let out = forward(inputs.clone());
                prep.finish(inputs, out)
            }
            OpsKind::UnTracked(prep) => prep.finish(forward(inputs)),
        }
    }

    fn causal_conv_silu_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        grad_out: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        let [x, w, b, g] = [x, weight, bias, grad_out].map(|t| t.into_parts().0);
        let (gx, gw, gb) = B::causal_conv_silu_backward(x, w, b, g);
        let wrap = <Self as AutodiffBackend>::from_inner;
        (wrap(gx), wrap(gw), wrap(gb))
    }

    fn selective_scan(
        u: FloatTensor<Self>,
        delta: FloatTensor<Self>,
        delta_bias: FloatTensor<Self>,
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        c: FloatTensor<Self>,
        d: FloatTensor<Self>,
        z: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let nodes = [&u, &delta, &delta_bias, &a, &b, &c, &d, &z].map(|t| t.node());
        let [u, delta, delta_bias, a, b, c, d, z] =
            [u, delta, delta_bias, a, b, c, d, z].map(|t| t.into_parts().0);
        let forward = |[u, delta, delta_bias, a, b, c, d, z]: [FloatTensor<B>; 8]| {
            B::selective_scan(u, delta, delta_bias, a, b, c, d, z)
        };
        let inputs = [u, delta, delta_bias, a, b, c, d, z];
        match SelectiveScanBackward
            .prepare::<C>(nodes)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let out = forward(inputs.clone());
                prep.finish(ScanState(inputs), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(forward(inputs)),
        }
    }

    fn selective_scan_backward(
        u: FloatTensor<Self>,
        delta: FloatTensor<Self>,
        delta_bias: FloatTensor<Self>,
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        c: FloatTensor<Self>,
        d: FloatTensor<Self>,
        z: FloatTensor<Self>,
        grad_out: FloatTensor<Self>,
    ) -> (
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
    ) {
        // Not differentiable again (no second-order use): computed on the inner backend, untracked.
        let [u, delta, delta_bias, a, b, c, d, z, grad_out] =
            [u, delta, delta_bias, a, b, c, d, z, grad_out].map(|t| t.into_parts().0);
        let g = B::selective_scan_backward(u, delta, delta_bias, a, b, c, d, z, grad_out);
        let wrap = <Self as AutodiffBackend>::from_inner;
        (
            wrap(g.0),
            wrap(g.1),
            wrap(g.2),
            wrap(g.3),
            wrap(g.4),
            wrap(g.5),
            wrap(g.6),
            wrap(g.7),
        )
    }

    fn gather_rows(values: FloatTensor<Self>, index: IntTensor<Self>) -> FloatTensor<Self> {
        let nodes = [values.node()];
        let values = values.into_parts().0;
        let rows = values.shape().dims::<2>()[0];
        let out = B::gather_rows(values, index.clone());
        match GatherRowsBackward
            .prepare::<C>(nodes)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish((index, rows), out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }

    fn gather_rows_backward(
        index: IntTensor<Self>,
        grad_out: FloatTensor<Self>,
        rows: usize,
    ) -> FloatTensor<Self> {
        let grad = B::gather_rows_backward(index, grad_out.into_parts().0, rows);
        <Self as AutodiffBackend>::from_inner(grad)
    }

    fn fused_leaky_relu(x: FloatTensor<Self>, slope: f32) -> FloatTensor<Self> {
        let nodes = [x.node()];
        let x = x.into_parts().0;
        let out = B::fused_leaky_relu(x, slope);
        match (LeakyReluBackward { slope })
            .prepare::<C>(nodes)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish(out.clone(), out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }

    fn fused_leaky_relu_backward(
        out: FloatTensor<Self>,
        grad_out: FloatTensor<Self>,
        slope: f32,
    ) -> FloatTensor<Self> {
        let [out, grad_out] = [out, grad_out].map(|t| t.into_parts().0);
        <Self as AutodiffBackend>::from_inner(B::fused_leaky_relu_backward(out, grad_out, slope))
    }

    fn batch_norm_rows(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        relu: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        let nodes = [&x, &gamma, &beta].map(|t| t.node());
        let [x, gamma, beta] = [x, gamma, beta].map(|t| t.into_parts().0);
        let (out, stats) = B::batch_norm_rows(x.clone(), gamma.clone(), beta, relu);
        // The statistics feed the running ones only: no gradient.
        let untracked_stats = <Self as AutodiffBackend>::from_inner(stats.clone());
        let out = match (BatchNormBackward { relu })
            .prepare::<C>(nodes)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish([x, out.clone(), gamma, stats], out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        };
        (out, untracked_stats)
    }

    fn batch_norm_rows_backward(
        x: FloatTensor<Self>,
        out: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        stats: FloatTensor<Self>,
        grad_out: FloatTensor<Self>,
        relu: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        let [x, out, gamma, stats, grad_out] =
            [x, out, gamma, stats, grad_out].map(|t| t.into_parts().0);
        let (gx, gg, gb) = B::batch_norm_rows_backward(x, out, gamma, stats, grad_out, relu);
        let wrap = <Self as AutodiffBackend>::from_inner;
        (wrap(gx), wrap(gg), wrap(gb))
    }
}

#[derive(Debug)]
struct SelectiveScanBackward;

/// The scan's eight inputs, kept for the backward (the states are recomputed from them).
#[derive(Debug, Clone)]
struct ScanState<T>([T; 8]);

impl<B: PointOps> Backward<B, 8> for SelectiveScanBackward {
    type State = ScanState<FloatTensor<B>>;

    fn backward(self, ops: Ops<Self::State, 8>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad_out = grads.consume::<B>(&ops.node);
        let [u, delta, delta_bias, a, b, c, d, z] = ops.state.0;
        let g = B::selective_scan_backward(u, delta, delta_bias, a, b, c, d, z, grad_out);
        register_parents::<B, 8>(
            ops.parents.map(|p| p.map(|node| node.id)),
            [g.0, g.1, g.2, g.3, g.4, g.5, g.6, g.7],
            grads,
        );
    }
}

#[derive(Debug)]
struct CausalConvBackward;

impl<B: PointOps> Backward<B, 3> for CausalConvBackward {
    type State = [FloatTensor<B>; 3];

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad_out = grads.consume::<B>(&ops.node);
        let [x, weight, bias] = ops.state;
        let (gx, gw, gb) = B::causal_conv_silu_backward(x, weight, bias, grad_out);
        register_parents::<B, 3>(
            ops.parents.map(|p| p.map(|node| node.id)),
            [gx, gw, gb],
            grads,
        );
    }
}

/// Hands each tracked parent its gradient (untracked parents' gradients are dropped).
fn register_parents<B: PointOps, const N: usize>(
    parents: [Option<NodeId>; N],
    gradients: [FloatTensor<B>; N],
    grads: &mut Gradients,
) {
    for (parent, grad) in parents.into_iter().zip(gradients) {
        if let Some(id) = parent {
            grads.register::<B>(id, grad);
        }
    }
}

#[derive(Debug)]
struct BatchNormBackward {
    relu: bool,
}

impl<B: PointOps> Backward<B, 3> for BatchNormBackward {
    /// The input, the output, `gamma` and the batch statistics.
    type State = [FloatTensor<B>; 4];

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad_out = grads.consume::<B>(&ops.node);
        let [x, out, gamma, stats] = ops.state;
        let (gx, gg, gb) = B::batch_norm_rows_backward(x, out, gamma, stats, grad_out, self.relu);
        register_parents::<B, 3>(
            ops.parents.map(|p| p.map(|node| node.id)),
            [gx, gg, gb],
            grads,
        );
    }
}

#[derive(Debug)]
struct LeakyReluBackward {
    slope: f32,
}

impl<B: PointOps> Backward<B, 1> for LeakyReluBackward {
    /// The output (its sign is the input's).
    type State = FloatTensor<B>;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad_out = grads.consume::<B>(&ops.node);
        let gx = B::fused_leaky_relu_backward(ops.state, grad_out, self.slope);
        register_parents::<B, 1>(ops.parents.map(|p| p.map(|node| node.id)), [gx], grads);
    }
}

#[derive(Debug)]
struct GatherRowsBackward;

impl<B: PointOps> Backward<B, 1> for GatherRowsBackward {
    /// The index and the number of rows gathered from.
    type State = (IntTensor<B>, usize);

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad_out = grads.consume::<B>(&ops.node);
        let (index, rows) = ops.state;
        let grad = B::gather_rows_backward(index, grad_out, rows);
        register_parents::<B, 1>(ops.parents.map(|p| p.map(|node| node.id)), [grad], grads);
    }
}
