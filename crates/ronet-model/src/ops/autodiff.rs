//! [`PointOps`] on autodiff devices: the index ops run on the inner backend (indices carry no
//! gradient; gathers with them backpropagate through Burn's own `gather` backward), and the selective
//! scan records a node whose backward is [`PointOps::selective_scan_backward`] — one reverse scan, so
//! the cost stays linear in the sequence length.

use burn::backend::autodiff::checkpoint::{base::Checkpointer, strategy::CheckpointStrategy};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::{FloatTensor, IntTensor};
use burn::backend::{Autodiff, AutodiffBackend};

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
        B::knn(points.into_parts().0, queries.into_parts().0, k, exclude_self)
    }

    fn ball_query(
        points: FloatTensor<Self>,
        queries: FloatTensor<Self>,
        radius: f32,
        k: usize,
    ) -> IntTensor<Self> {
        B::ball_query(points.into_parts().0, queries.into_parts().0, radius, k)
    }

    fn selective_scan(
        u: FloatTensor<Self>,
        delta: FloatTensor<Self>,
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        c: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (u, u_node) = u.into_parts();
        let (delta, delta_node) = delta.into_parts();
        let (a, a_node) = a.into_parts();
        let (b, b_node) = b.into_parts();
        let (c, c_node) = c.into_parts();
        let nodes = [u_node, delta_node, a_node, b_node, c_node];
        match SelectiveScanBackward.prepare::<C>(nodes).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let y = B::selective_scan(u.clone(), delta.clone(), a.clone(), b.clone(), c.clone());
                prep.finish(ScanState { u, delta, a, b, c }, y)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::selective_scan(u, delta, a, b, c)),
        }
    }

    fn selective_scan_backward(
        u: FloatTensor<Self>,
        delta: FloatTensor<Self>,
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        c: FloatTensor<Self>,
        grad_y: FloatTensor<Self>,
    ) -> (
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
    ) {
        // Not differentiable again (no second-order use): computed on the inner backend, untracked.
        let (gu, gd, ga, gb, gc) = B::selective_scan_backward(
            u.into_parts().0,
            delta.into_parts().0,
            a.into_parts().0,
            b.into_parts().0,
            c.into_parts().0,
            grad_y.into_parts().0,
        );
        (
            <Self as AutodiffBackend>::from_inner(gu),
            <Self as AutodiffBackend>::from_inner(gd),
            <Self as AutodiffBackend>::from_inner(ga),
            <Self as AutodiffBackend>::from_inner(gb),
            <Self as AutodiffBackend>::from_inner(gc),
        )
    }
}

#[derive(Debug)]
struct SelectiveScanBackward;

/// The scan's inputs, kept for the backward (the states are recomputed from them).
#[derive(Debug, Clone)]
struct ScanState<T> {
    u: T,
    delta: T,
    a: T,
    b: T,
    c: T,
}

impl<B: PointOps> Backward<B, 5> for SelectiveScanBackward {
    type State = ScanState<FloatTensor<B>>;

    fn backward(self, ops: Ops<Self::State, 5>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad_y = grads.consume::<B>(&ops.node);
        let ScanState { u, delta, a, b, c } = ops.state;
        let (gu, gd, ga, gb, gc) = B::selective_scan_backward(u, delta, a, b, c, grad_y);
        for (parent, grad) in ops.parents.into_iter().zip([gu, gd, ga, gb, gc]) {
            if let Some(node) = parent {
                grads.register::<B>(node.id, grad);
            }
        }
    }
}
