//! Ground truth from a bag: every stamped transform (the ground-truth topic, `/tf`, `/tf_static`)
//! as an edge of a frame tree, looked up between two frames at a scan's stamp through any number
//! of hops, each dynamic hop interpolated (slerp + linear) between the two stamps around it.
//! Never extrapolated: a stamp outside a hop's time range has no pose.

use std::collections::{HashMap, HashSet, VecDeque};

use nalgebra::{Rotation3, Translation3, UnitQuaternion};

use super::wire::StampedPose;
use crate::geometry::{Pose, inverse};

/// The stamped poses of one edge `parent → child` (the child's pose in the parent).
#[derive(Debug, Clone, Default)]
struct Track {
    samples: Vec<(i64, Pose)>,
    sorted: bool,
}

impl Track {
    fn at(&self, stamp_ns: i64) -> Option<Pose> {
        debug_assert!(self.sorted);
        let s = &self.samples;
        let i = s.partition_point(|(t, _)| *t < stamp_ns);
        if i < s.len() && s[i].0 == stamp_ns {
            return Some(s[i].1);
        }
        if i == 0 || i == s.len() {
            return None;
        }
        let ((t0, p0), (t1, p1)) = (s[i - 1], s[i]);
        let w = (stamp_ns - t0) as f64 / (t1 - t0) as f64;
        Some(interpolate(&p0, &p1, w))
    }

    fn range(&self) -> Option<(i64, i64)> {
        Some((self.samples.first()?.0, self.samples.last()?.0))
    }
}

/// `p0` to `p1` at `w ∈ [0, 1]`: the rotation by slerp, the translation linearly.
pub fn interpolate(p0: &Pose, p1: &Pose, w: f64) -> Pose {
    let q = |p: &Pose| {
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
            p.fixed_view::<3, 3>(0, 0).into_owned(),
        ))
    };
    let rotation = q(p0).slerp(&q(p1), w);
    let t0 = p0.fixed_view::<3, 1>(0, 3).into_owned();
    let t1 = p1.fixed_view::<3, 1>(0, 3).into_owned();
    let t = t0 + (t1 - t0) * w;
    (Translation3::from(t) * rotation).to_homogeneous()
}

/// Why a lookup found no pose.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LookupError {
    /// No chain of transforms joins the two frames.
    NotConnected,
    /// A hop of the chain has no sample before or after the stamp.
    OutOfRange {
        parent: String,
        child: String,
        first_ns: i64,
        last_ns: i64,
    },
}

/// All transforms of a bag, by edge.
#[derive(Debug, Clone, Default)]
pub struct FrameTree {
    dynamic: HashMap<(String, String), Track>,
    fixed: HashMap<(String, String), Pose>,
}

impl FrameTree {
    /// Adds a transform; `fixed` for `/tf_static` (valid at all times).
    pub fn add(&mut self, pose: StampedPose, fixed: bool) {
        let key = (pose.parent, pose.child);
        if fixed {
            self.fixed.insert(key, pose.pose);
        } else {
            let track = self.dynamic.entry(key).or_default();
            track.samples.push((pose.stamp_ns, pose.pose));
            track.sorted = false;
        }
    }

    /// Sorts every track by stamp (bags may hold stamps out of order); of equal stamps the first
    /// recorded is kept.
    pub fn finish(&mut self) {
        for track in self.dynamic.values_mut() {
            track.samples.sort_by_key(|(t, _)| *t);
            track.samples.dedup_by_key(|(t, _)| *t);
            track.sorted = true;
        }
    }

    /// The stamps a dynamic edge covers.
    pub fn range(&self, parent: &str, child: &str) -> Option<(i64, i64)> {
        self.dynamic
            .get(&(parent.to_owned(), child.to_owned()))?
            .range()
    }

    /// Every `(parent, child)` edge with its sample count (0 for a static one).
    pub fn edges(&self) -> Vec<(String, String, usize)> {
        let mut out: Vec<_> = self
            .dynamic
            .iter()
            .map(|((p, c), t)| (p.clone(), c.clone(), t.samples.len()))
            .chain(self.fixed.keys().map(|(p, c)| (p.clone(), c.clone(), 0)))
            .collect();
        out.sort();
        out
    }

    /// `target`'s pose in `frame` at `stamp_ns` (maps `target` coordinates into `frame`), through
    /// the shortest chain of edges, each walked either way.
    pub fn lookup(&self, frame: &str, target: &str, stamp_ns: i64) -> Result<Pose, LookupError> {
        if frame == target {
            return Ok(Pose::identity());
        }
        // Breadth-first over frames; an edge (p, c) joins p and c both ways.
        let mut neighbors: HashMap<&str, Vec<(&str, &str, &str)>> = HashMap::new();
        for (p, c) in self.dynamic.keys().chain(self.fixed.keys()) {
            neighbors.entry(p).or_default().push((c, p, c));
            neighbors.entry(c).or_default().push((p, p, c));
        }
        let mut came_from: HashMap<&str, (&str, &str, &str)> = HashMap::new();
        let mut seen: HashSet<&str> = HashSet::from([frame]);
        let mut queue = VecDeque::from([frame]);
        while let Some(at) = queue.pop_front() {
            if at == target {
                break;
            }
            for &(next, p, c) in neighbors.get(at).into_iter().flatten() {
                if seen.insert(next) {
                    came_from.insert(next, (at, p, c));
                    queue.push_back(next);
                }
            }
        }
        if !came_from.contains_key(target) {
            return Err(LookupError::NotConnected);
        }
        // Walk back from the target: pose of `node` in `frame` = pose(prev) · step(prev → node).
        let mut chain = Vec::new();
        let mut node = target;
        while node != frame {
            let (prev, p, c) = came_from[node];
            chain.push((prev, p, c));
            node = prev;
        }
        let mut pose = Pose::identity();
        for &(prev, p, c) in chain.iter().rev() {
            let edge = self.edge(p, c, stamp_ns)?;
            // The edge is c's pose in p; walking p → c multiplies it, c → p its inverse.
            pose *= if prev == p { edge } else { inverse(&edge) };
        }
        Ok(pose)
    }

    fn edge(&self, parent: &str, child: &str, stamp_ns: i64) -> Result<Pose, LookupError> {
        let key = (parent.to_owned(), child.to_owned());
        if let Some(track) = self.dynamic.get(&key) {
            return track.at(stamp_ns).ok_or_else(|| {
                let (first_ns, last_ns) = track.range().unwrap_or((0, 0));
                LookupError::OutOfRange {
                    parent: parent.to_owned(),
                    child: child.to_owned(),
                    first_ns,
                    last_ns,
                }
            });
        }
        Ok(self.fixed[&key])
    }
}
