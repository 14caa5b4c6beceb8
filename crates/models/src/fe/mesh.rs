//! A structured mesh of axis-aligned bricks (8-node hexahedra) for a layered road block: fine and uniform
//! under the tire, growing geometrically away from it, with a mesh line on every layer interface.
//!
//! Coordinates: x along the road, y across it, z depth (positive down, surface at z = 0), metres. The
//! block is the quarter x >= 0, y >= 0 of the road; the planes x = 0 and y = 0 are symmetry planes.

/// Node coordinates along one axis: elements of `fine_h` up to (at least) `fine_until`, then sizes
/// growing by `growth` up to `max_h`, scaled so the last node lands on `length`.
pub fn graded_axis(length: f64, fine_h: f64, fine_until: f64, growth: f64, max_h: f64) -> Vec<f64> {
    // Whole fine elements of exactly `fine_h` covering `fine_until` (so a sweep that moves the patch
    // edge keeps the element size under the tire), unless the block ends first.
    let n_fine = (fine_until / fine_h - 1e-9).ceil().max(1.0) as usize;
    let mut nodes = vec![0.0];
    for i in 1..=n_fine {
        let x = fine_h * i as f64;
        if x >= length - 1e-9 {
            nodes.push(length);
            return nodes;
        }
        nodes.push(x);
    }
    extend_graded(
        &mut nodes,
        fine_h * n_fine as f64,
        length,
        fine_h * growth,
        growth,
        max_h,
    );
    nodes
}

/// Append nodes from `start` (already present) to `end`: sizes h0, h0 g, h0 g², ... capped at `max_h`,
/// then scaled to fit the interval exactly (whichever of dropping or keeping the overshooting element
/// distorts the sizes less).
fn extend_graded(nodes: &mut Vec<f64>, start: f64, end: f64, h0: f64, growth: f64, max_h: f64) {
    let length = end - start;
    if length <= 1e-12 {
        return;
    }
    let mut sizes = Vec::new();
    let (mut h, mut total) = (h0.min(max_h), 0.0);
    while total < length {
        sizes.push(h);
        total += h;
        h = (h * growth).min(max_h);
    }
    if sizes.len() > 1 {
        let without = total - sizes[sizes.len() - 1];
        // Scale factors to fit: keep all (shrink) or drop the last (stretch).
        if (length / without - 1.0).abs() < (1.0 - length / total).abs() {
            sizes.pop();
            total = without;
        }
    }
    let scale = length / total;
    let mut x = start;
    for s in sizes {
        x += s * scale;
        nodes.push(x);
    }
    *nodes.last_mut().unwrap() = end;
}

/// Depth nodes through a layer stack: in each layer, sizes start at `top_h` under the layer top and grow
/// with depth (`growth`, capped at `max_h`). Layer interfaces are always nodes.
pub fn layered_depth_axis(thicknesses: &[f64], top_h: f64, growth: f64, max_h: f64) -> Vec<f64> {
    let mut nodes = vec![0.0];
    let mut top = 0.0;
    for &t in thicknesses {
        extend_graded(&mut nodes, top, top + t, top_h, growth, max_h);
        top += t;
    }
    nodes
}

#[derive(Debug, Clone)]
pub struct BrickMesh {
    pub xs: Vec<f64>,
    pub ys: Vec<f64>,
    pub zs: Vec<f64>,
    /// Layer index of each row of elements in depth (zs.len() - 1 entries).
    pub layer_of_row: Vec<usize>,
}

impl BrickMesh {
    /// `layer_tops`: the depth of each layer's top, ascending, first 0.
    pub fn new(xs: Vec<f64>, ys: Vec<f64>, zs: Vec<f64>, layer_tops: &[f64]) -> BrickMesh {
        let layer_of_row = zs
            .windows(2)
            .map(|w| {
                let mid = 0.5 * (w[0] + w[1]);
                layer_tops.iter().rposition(|&t| t <= mid).unwrap_or(0)
            })
            .collect();
        BrickMesh {
            xs,
            ys,
            zs,
            layer_of_row,
        }
    }

    pub fn nodes_per_axis(&self) -> [usize; 3] {
        [self.xs.len(), self.ys.len(), self.zs.len()]
    }

    pub fn elements_per_axis(&self) -> [usize; 3] {
        [self.xs.len() - 1, self.ys.len() - 1, self.zs.len() - 1]
    }

    pub fn node_count(&self) -> usize {
        self.xs.len() * self.ys.len() * self.zs.len()
    }

    pub fn element_count(&self) -> usize {
        let [a, b, c] = self.elements_per_axis();
        a * b * c
    }

    pub fn node(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.xs.len() * (j + self.ys.len() * k)
    }

    pub fn node_ijk(&self, n: usize) -> [usize; 3] {
        let (nx, ny) = (self.xs.len(), self.ys.len());
        [n % nx, (n / nx) % ny, n / (nx * ny)]
    }

    pub fn node_xyz(&self, n: usize) -> [f64; 3] {
        let [i, j, k] = self.node_ijk(n);
        [self.xs[i], self.ys[j], self.zs[k]]
    }

    pub fn element(&self, i: usize, j: usize, k: usize) -> usize {
        let [ex, ey, _] = self.elements_per_axis();
        i + ex * (j + ey * k)
    }

    pub fn element_ijk(&self, e: usize) -> [usize; 3] {
        let [ex, ey, _] = self.elements_per_axis();
        [e % ex, (e / ex) % ey, e / (ex * ey)]
    }

    /// The element's 8 nodes in the brick's local order (x fastest, then y, then z: local node
    /// l = dx + 2 dy + 4 dz).
    pub fn element_nodes(&self, e: usize) -> [usize; 8] {
        let [i, j, k] = self.element_ijk(e);
        let mut out = [0; 8];
        for (l, o) in out.iter_mut().enumerate() {
            *o = self.node(i + (l & 1), j + ((l >> 1) & 1), k + ((l >> 2) & 1));
        }
        out
    }

    /// Element edge lengths (x, y, z).
    pub fn element_size(&self, e: usize) -> [f64; 3] {
        let [i, j, k] = self.element_ijk(e);
        [
            self.xs[i + 1] - self.xs[i],
            self.ys[j + 1] - self.ys[j],
            self.zs[k + 1] - self.zs[k],
        ]
    }

    pub fn element_centroid(&self, e: usize) -> [f64; 3] {
        let [i, j, k] = self.element_ijk(e);
        [
            0.5 * (self.xs[i] + self.xs[i + 1]),
            0.5 * (self.ys[j] + self.ys[j + 1]),
            0.5 * (self.zs[k] + self.zs[k + 1]),
        ]
    }

    pub fn element_layer(&self, e: usize) -> usize {
        self.layer_of_row[self.element_ijk(e)[2]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn graded_axis_is_fine_then_growing_and_ends_exactly() {
        let x = graded_axis(50.0, 0.3, 1.2, 1.3, 5.0);
        assert_eq!(x[0], 0.0);
        assert_eq!(*x.last().unwrap(), 50.0);
        for w in x.windows(2) {
            assert!(w[1] > w[0]);
        }
        // Four fine elements of 0.3 m.
        for i in 0..4 {
            assert!((x[i + 1] - x[i] - 0.3).abs() < 1e-12);
        }
        let sizes: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();
        assert!(sizes.iter().all(|&s| s <= 5.0 * 1.2 + 1e-9));
        assert!(sizes[4] > 0.3 && sizes[4] < 0.6);
    }

    #[test]
    fn depth_axis_has_every_interface() {
        let z = layered_depth_axis(&[0.5, 1.5, 1.5, 3.5], 0.3, 1.4, 1.0);
        for t in [0.0, 0.5, 2.0, 3.5, 7.0] {
            assert!(
                z.iter().any(|&v| (v - t).abs() < 1e-12),
                "{t} missing from {z:?}"
            );
        }
        let m = BrickMesh::new(
            vec![0.0, 1.0],
            vec![0.0, 1.0],
            z.clone(),
            &[0.0, 0.5, 2.0, 3.5],
        );
        assert_eq!(m.layer_of_row[0], 0);
        assert_eq!(*m.layer_of_row.last().unwrap(), 3);
        let e = m.element(0, 0, 0);
        assert_eq!(m.element_nodes(e)[7], m.node(1, 1, 1));
    }
}
