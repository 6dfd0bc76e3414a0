//! A bounding-volume hierarchy over the static primitives of a street (median split on the
//! longest axis), for nearest-hit and any-hit (shadow, visibility) queries.

use crate::shapes::{Aabb, Ray, Shape, ShapeHit};
use nalgebra::Vector3;

const LEAF_SIZE: usize = 4;

#[derive(Clone, Debug)]
struct Node {
    bounds: Aabb,
    /// Leaf: first primitive and count; inner: `count == 0` and `first` is the right child
    /// (the left child follows the node).
    first: u32,
    count: u32,
}

/// A BVH over `shapes`; queries return indices into the slice it was built from.
#[derive(Clone, Debug)]
pub struct Bvh {
    nodes: Vec<Node>,
    order: Vec<u32>,
}

/// Reciprocal direction with huge values for zero components (slab test stays correct).
pub(crate) fn inverse_direction(d: &Vector3<f64>) -> Vector3<f64> {
    d.map(|v| if v.abs() > 1e-300 { 1.0 / v } else { f64::INFINITY.copysign(v) })
}

impl Bvh {
    /// Builds the hierarchy.
    pub fn build(shapes: &[Shape]) -> Bvh {
        let bounds: Vec<Aabb> = shapes.iter().map(Shape::bounds).collect();
        let mut order: Vec<u32> = (0..shapes.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * shapes.len() / LEAF_SIZE + 1);
        if !shapes.is_empty() {
            build_node(&bounds, &mut order, 0, shapes.len(), &mut nodes);
        }
        Bvh { nodes, order }
    }

    /// The nearest hit with `t_min < t < t_max`, as (primitive index, hit).
    pub fn nearest(&self, shapes: &[Shape], ray: &Ray, t_min: f64, t_max: f64) -> Option<(usize, ShapeHit)> {
        let inv = inverse_direction(&ray.dir);
        let mut best: Option<(usize, ShapeHit)> = None;
        let mut limit = t_max;
        self.walk(&ray.origin, &inv, &mut limit, |i, limit| {
            if let Some(h) = shapes[i].intersect(ray, t_min, *limit) {
                *limit = h.t;
                best = Some((i, h));
            }
            false
        });
        best
    }

    /// Whether anything is hit with `t_min < t < t_max` (shadow and visibility rays).
    pub fn any(&self, shapes: &[Shape], ray: &Ray, t_min: f64, t_max: f64) -> bool {
        let inv = inverse_direction(&ray.dir);
        let mut limit = t_max;
        let mut found = false;
        self.walk(&ray.origin, &inv, &mut limit, |i, limit| {
            found = shapes[i].intersect(ray, t_min, *limit).is_some();
            found
        });
        found
    }

    /// Visits the primitives of every leaf the ray enters before `limit`; `visit` may shrink
    /// `limit` and returns true to stop.
    fn walk(
        &self,
        origin: &nalgebra::Point3<f64>,
        inv: &Vector3<f64>,
        limit: &mut f64,
        mut visit: impl FnMut(usize, &mut f64) -> bool,
    ) {
        if self.nodes.is_empty() {
            return;
        }
        let mut stack = [0u32; 64];
        let mut top = 1usize;
        while top > 0 {
            top -= 1;
            let node = &self.nodes[stack[top] as usize];
            if node.bounds.hit(origin, inv, *limit).is_none() {
                continue;
            }
            if node.count > 0 {
                let first = node.first as usize;
                for &i in &self.order[first..first + node.count as usize] {
                    if visit(i as usize, limit) {
                        return;
                    }
                }
            } else {
                let left = stack[top] + 1;
                let right = node.first;
                // Visit the nearer child first: it is pushed last.
                let tl = self.nodes[left as usize].bounds.hit(origin, inv, *limit);
                let tr = self.nodes[right as usize].bounds.hit(origin, inv, *limit);
                match (tl, tr) {
                    (Some(a), Some(b)) => {
                        let (near, far) = if a <= b { (left, right) } else { (right, left) };
                        stack[top] = far;
                        stack[top + 1] = near;
                        top += 2;
                    }
                    (Some(_), None) => {
                        stack[top] = left;
                        top += 1;
                    }
                    (None, Some(_)) => {
                        stack[top] = right;
                        top += 1;
                    }
                    (None, None) => {}
                }
            }
        }
    }
}

fn build_node(bounds: &[Aabb], order: &mut [u32], first: usize, count: usize, nodes: &mut Vec<Node>) -> usize {
    let index = nodes.len();
    let slice = &mut order[first..first + count];
    let node_bounds = slice.iter().fold(Aabb::empty(), |b, &i| b.union(&bounds[i as usize]));
    nodes.push(Node { bounds: node_bounds, first: first as u32, count: count as u32 });
    if count <= LEAF_SIZE {
        return index;
    }
    let mid = sah_split(bounds, slice).unwrap_or_else(|| median_split(bounds, slice));
    build_node(bounds, order, first, mid, nodes);
    let right = build_node(bounds, order, first + mid, count - mid, nodes);
    nodes[index].first = right as u32;
    nodes[index].count = 0;
    index
}

fn surface_area(b: &Aabb) -> f64 {
    let e = (b.max - b.min).map(|v| v.max(0.0));
    e.x * e.y + e.y * e.z + e.z * e.x
}

const BINS: usize = 16;

/// Partitions `slice` where the surface-area heuristic is lowest; `None` if no split beats a leaf.
fn sah_split(bounds: &[Aabb], slice: &mut [u32]) -> Option<usize> {
    let centres = slice.iter().fold(Aabb::empty(), |b, &i| {
        let c = bounds[i as usize].centre();
        b.union(&Aabb { min: c, max: c })
    });
    let mut best: Option<(f64, usize, usize)> = None; // cost, axis, bins on the left
    for axis in 0..3 {
        let (lo, hi) = (centres.min[axis], centres.max[axis]);
        if hi - lo < 1e-9 {
            continue;
        }
        let bin_of =
            |i: u32| (((bounds[i as usize].centre()[axis] - lo) / (hi - lo) * BINS as f64) as usize).min(BINS - 1);
        let mut bin_bounds = [Aabb::empty(); BINS];
        let mut bin_count = [0usize; BINS];
        for &i in slice.iter() {
            let b = bin_of(i);
            bin_bounds[b] = bin_bounds[b].union(&bounds[i as usize]);
            bin_count[b] += 1;
        }
        for split in 1..BINS {
            let (mut left, mut nl) = (Aabb::empty(), 0);
            for b in 0..split {
                left = left.union(&bin_bounds[b]);
                nl += bin_count[b];
            }
            let (mut right, mut nr) = (Aabb::empty(), 0);
            for b in split..BINS {
                right = right.union(&bin_bounds[b]);
                nr += bin_count[b];
            }
            if nl == 0 || nr == 0 {
                continue;
            }
            let cost = surface_area(&left) * nl as f64 + surface_area(&right) * nr as f64;
            if best.is_none_or(|(c, _, _)| cost < c) {
                best = Some((cost, axis, split));
            }
        }
    }
    let (_, axis, split) = best?;
    let (lo, hi) = (centres.min[axis], centres.max[axis]);
    let mut left = 0;
    for j in 0..slice.len() {
        let b = (((bounds[slice[j] as usize].centre()[axis] - lo) / (hi - lo) * BINS as f64) as usize).min(BINS - 1);
        if b < split {
            slice.swap(left, j);
            left += 1;
        }
    }
    (left > 0 && left < slice.len()).then_some(left)
}

/// Splits at the median centre along the longest axis of the centres.
fn median_split(bounds: &[Aabb], slice: &mut [u32]) -> usize {
    let centres = slice.iter().fold(Aabb::empty(), |b, &i| {
        let c = bounds[i as usize].centre();
        b.union(&Aabb { min: c, max: c })
    });
    let extent = centres.max - centres.min;
    let axis = if extent.x >= extent.y && extent.x >= extent.z {
        0
    } else if extent.y >= extent.z {
        1
    } else {
        2
    };
    let mid = slice.len() / 2;
    slice.select_nth_unstable_by(mid, |&a, &b| {
        bounds[a as usize].centre()[axis].total_cmp(&bounds[b as usize].centre()[axis]).then(a.cmp(&b))
    });
    mid
}

#[cfg(test)]
mod tests {
    use super::*;
    use allday_base::SeededRng;
    use nalgebra::Point3;

    #[test]
    fn bvh_agrees_with_brute_force() {
        let mut rng = SeededRng::new(3);
        let mut u = |lo: f64, hi: f64| lo + (hi - lo) * rng.next_f64();
        let shapes: Vec<Shape> = (0..300)
            .map(|i| {
                let c = Point3::new(u(-50.0, 50.0), u(-50.0, 50.0), u(0.0, 5.0));
                if i % 3 == 0 {
                    Shape::Cylinder { base: Point3::new(c.x, c.y, 0.0), radius: u(0.1, 2.0), height: u(0.5, 8.0) }
                } else {
                    Shape::oriented_box(c, Vector3::new(u(0.2, 6.0), u(0.2, 6.0), u(0.2, 4.0)), u(-3.0, 3.0))
                }
            })
            .collect();
        let bvh = Bvh::build(&shapes);
        for _ in 0..2000 {
            let ray = Ray {
                origin: Point3::new(u(-60.0, 60.0), u(-60.0, 60.0), u(0.0, 6.0)),
                dir: Vector3::new(u(-1.0, 1.0), u(-1.0, 1.0), u(-0.3, 0.3)),
            };
            let brute = shapes
                .iter()
                .enumerate()
                .filter_map(|(i, s)| s.intersect(&ray, 1e-6, 500.0).map(|h| (i, h.t)))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let fast = bvh.nearest(&shapes, &ray, 1e-6, 500.0).map(|(i, h)| (i, h.t));
            assert_eq!(brute.map(|b| b.0), fast.map(|f| f.0));
            if let (Some(b), Some(f)) = (brute, fast) {
                assert!((b.1 - f.1).abs() < 1e-12);
            }
            assert_eq!(bvh.any(&shapes, &ray, 1e-6, 500.0), brute.is_some());
        }
    }
}
