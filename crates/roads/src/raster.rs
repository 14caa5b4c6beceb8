//! The dense raster of the traces and the image operations of the kernel-density method: Gaussian
//! smoothing, a threshold, hole filling and Zhang-Suen thinning to a one-cell skeleton.

use crate::traces::Traces;

/// A dense grid over the traces' bounding box (with a margin), row-major from its lower left cell.
#[derive(Debug, Clone)]
pub struct Raster {
    pub nx: usize,
    pub ny: usize,
    /// Cell index (as in [`Traces::cell_of`]) of the raster's (0, 0).
    pub origin: (i32, i32),
    pub cell_m: f64,
    pub data: Vec<f32>,
}

/// A raster larger than this many cells (32 x 16 km at 4 m; about 600 MB for the learner's rasters) is
/// refused: raise the cell size, or learn a smaller area.
pub const MAX_CELLS: usize = 32 << 20;

/// Why the traces give no raster, so no road network.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TraceError {
    #[error("no moving samples with a position (x/y or lat/lon)")]
    NoPositions,
    #[error(
        "no place was driven {min_traversals} times or more (roads.min_traversals): too few moving \
         samples with a position"
    )]
    TooFewTraversals { min_traversals: f32 },
    #[error(
        "the traces span {x_km:.1} x {y_km:.1} km, more than {max} cells of {cell_m} m: raise \
         roads.cell_m",
        max = MAX_CELLS
    )]
    TooLarge { x_km: f64, y_km: f64, cell_m: f64 },
    #[error(
        "too thin to judge the roads by: {moving} moving samples with a position over {span} of log \
         time, {short}",
        span = crate::span_words(*span_ms),
        short = if *moving < *min_samples {
            format!("fewer than roads.min_window_samples ({min_samples})")
        } else {
            format!("less than roads.min_window_hours ({min_hours} h)")
        }
    )]
    TooThin {
        moving: u64,
        span_ms: i64,
        min_samples: u64,
        min_hours: f64,
    },
    #[error(
        "the trucks' positions come more than {interval_s:.0} s apart (the median), sparser than the \
         {adapted:.0} s the learner adapts to and than roads.max_gap_s ({max_gap_s} s): raise \
         roads.max_gap_s and roads.max_step_m to join them",
        adapted = crate::traces::MAX_ADAPTED_INTERVAL_S
    )]
    TooSparse { interval_s: f64, max_gap_s: f64 },
    #[error(
        "the traces show no road of roads.min_new_road_m ({min_new_road_m} m) or longer: too few \
         traversals of any one place (roads.min_traversals {min_traversals})"
    )]
    NoRoad {
        min_new_road_m: f64,
        min_traversals: f64,
    },
}

impl Raster {
    /// The traces' weights (`z: false`) or mean heights (`z: true`, NaN without one), over the bounding
    /// box of the cells that weigh `min_weight` or more (and `margin` cells around it). Smoothing never
    /// lifts a cell above the heaviest around it, so lighter cells outside cannot become road; leaving
    /// them out keeps a stray fix kilometres away (a GNSS glitch) from blowing the raster up.
    pub fn from_traces(
        traces: &Traces,
        margin: usize,
        z: bool,
        min_weight: f32,
    ) -> Result<Raster, TraceError> {
        let (mut lo, mut hi) = ((i32::MAX, i32::MAX), (i32::MIN, i32::MIN));
        for (&(x, y), c) in &traces.cells {
            if c.weight >= min_weight {
                lo = (lo.0.min(x), lo.1.min(y));
                hi = (hi.0.max(x), hi.1.max(y));
            }
        }
        if lo.0 > hi.0 {
            return Err(if traces.cells.is_empty() {
                TraceError::NoPositions
            } else {
                TraceError::TooFewTraversals {
                    min_traversals: min_weight,
                }
            });
        }
        let m = margin as i32;
        let origin = (lo.0 - m, lo.1 - m);
        let nx = (hi.0 - lo.0) as usize + 1 + 2 * margin;
        let ny = (hi.1 - lo.1) as usize + 1 + 2 * margin;
        if nx.saturating_mul(ny) > MAX_CELLS {
            return Err(TraceError::TooLarge {
                x_km: nx as f64 * traces.params.cell_m / 1000.0,
                y_km: ny as f64 * traces.params.cell_m / 1000.0,
                cell_m: traces.params.cell_m,
            });
        }
        let mut data = vec![if z { f32::NAN } else { 0.0 }; nx * ny];
        for (&(x, y), c) in &traces.cells {
            let (ix, iy) = (x - origin.0, y - origin.1);
            if ix < 0 || iy < 0 || ix as usize >= nx || iy as usize >= ny {
                continue;
            }
            let i = iy as usize * nx + ix as usize;
            data[i] = if !z {
                c.weight
            } else if c.z_weight > 0.0 {
                (c.z_sum / c.z_weight as f64) as f32
            } else {
                f32::NAN
            };
        }
        Ok(Raster {
            nx,
            ny,
            origin,
            cell_m: traces.params.cell_m,
            data,
        })
    }

    /// Mine-grid coordinates of cell (ix, iy)'s centre.
    pub fn centre(&self, ix: usize, iy: usize) -> [f64; 2] {
        [
            (self.origin.0 as f64 + ix as f64 + 0.5) * self.cell_m,
            (self.origin.1 as f64 + iy as f64 + 0.5) * self.cell_m,
        ]
    }

    /// Bilinear value at a mine-grid point (0 outside).
    pub fn at(&self, x: f64, y: f64) -> f32 {
        let fx = x / self.cell_m - self.origin.0 as f64 - 0.5;
        let fy = y / self.cell_m - self.origin.1 as f64 - 0.5;
        if !(fx >= 0.0 && fy >= 0.0) {
            return 0.0;
        }
        let (ix, iy) = (fx as usize, fy as usize);
        if ix + 1 >= self.nx || iy + 1 >= self.ny {
            return 0.0;
        }
        let (tx, ty) = ((fx - ix as f64) as f32, (fy - iy as f64) as f32);
        let v = |i: usize, j: usize| self.data[j * self.nx + i];
        (1.0 - ty) * ((1.0 - tx) * v(ix, iy) + tx * v(ix + 1, iy))
            + ty * ((1.0 - tx) * v(ix, iy + 1) + tx * v(ix + 1, iy + 1))
    }

    /// Separable Gaussian smoothing with standard deviation `sigma_cells`.
    pub fn blurred(&self, sigma_cells: f64) -> Raster {
        if sigma_cells <= 0.0 {
            return self.clone();
        }
        let r = (3.0 * sigma_cells).ceil() as isize;
        let kernel: Vec<f32> = (-r..=r)
            .map(|k| (-(k as f64).powi(2) / (2.0 * sigma_cells * sigma_cells)).exp() as f32)
            .collect();
        let sum: f32 = kernel.iter().sum();
        let kernel: Vec<f32> = kernel.iter().map(|k| k / sum).collect();
        let along_x = convolve(&self.data, self.nx, self.ny, &kernel, 1, 0);
        let out = convolve(&along_x, self.nx, self.ny, &kernel, 0, 1);
        Raster {
            nx: self.nx,
            ny: self.ny,
            origin: self.origin,
            cell_m: self.cell_m,
            data: out,
        }
    }
}

/// One pass of a separable convolution along x (`dx = 1, dy = 0`) or y, scattering each non-zero cell
/// (most of a mine's grid is empty, so this skips most of the work).
fn convolve(data: &[f32], nx: usize, ny: usize, kernel: &[f32], dx: isize, dy: isize) -> Vec<f32> {
    let (nx, ny) = (nx as isize, ny as isize);
    let r = (kernel.len() / 2) as isize;
    let mut out = vec![0f32; data.len()];
    for y in 0..ny {
        for x in 0..nx {
            let v = data[(y * nx + x) as usize];
            if v == 0.0 {
                continue;
            }
            for (k, w) in kernel.iter().enumerate() {
                let o = k as isize - r;
                let (xx, yy) = (x + o * dx, y + o * dy);
                if (0..nx).contains(&xx) && (0..ny).contains(&yy) {
                    out[(yy * nx + xx) as usize] += v * w;
                }
            }
        }
    }
    out
}

/// A binary image on a raster's grid.
#[derive(Debug, Clone)]
pub struct Mask {
    pub nx: usize,
    pub ny: usize,
    pub on: Vec<bool>,
}

/// Each cell's distance to the nearest cell off the mask, in cells (0 off it): the half width of the
/// mask there. Chamfer distances 3-4 in two passes (Borgefors 1986, CVGIP 34(3)), within 8 % of the
/// Euclidean distance.
pub fn half_widths(mask: &Mask) -> Vec<f32> {
    let (nx, ny) = (mask.nx, mask.ny);
    let big = u32::MAX / 2;
    let mut d: Vec<u32> = mask.on.iter().map(|&on| if on { big } else { 0 }).collect();
    let at = |d: &[u32], x: isize, y: isize| -> u32 {
        if x < 0 || y < 0 || x as usize >= nx || y as usize >= ny {
            0
        } else {
            d[y as usize * nx + x as usize]
        }
    };
    for y in 0..ny as isize {
        for x in 0..nx as isize {
            let i = y as usize * nx + x as usize;
            if d[i] == 0 {
                continue;
            }
            let v = (at(&d, x - 1, y) + 3)
                .min(at(&d, x, y - 1) + 3)
                .min(at(&d, x - 1, y - 1) + 4)
                .min(at(&d, x + 1, y - 1) + 4);
            d[i] = d[i].min(v);
        }
    }
    for y in (0..ny as isize).rev() {
        for x in (0..nx as isize).rev() {
            let i = y as usize * nx + x as usize;
            if d[i] == 0 {
                continue;
            }
            let v = (at(&d, x + 1, y) + 3)
                .min(at(&d, x, y + 1) + 3)
                .min(at(&d, x + 1, y + 1) + 4)
                .min(at(&d, x - 1, y + 1) + 4);
            d[i] = d[i].min(v);
        }
    }
    d.into_iter().map(|v| v as f32 / 3.0).collect()
}

/// The eight neighbours in the order P2..P9 of Zhang and Suen (N, NE, E, SE, S, SW, W, NW), with y up.
pub const NEIGHBOURS: [(isize, isize); 8] = [
    (0, 1),
    (1, 1),
    (1, 0),
    (1, -1),
    (0, -1),
    (-1, -1),
    (-1, 0),
    (-1, 1),
];

impl Mask {
    pub fn threshold(r: &Raster, at_least: f32) -> Mask {
        Mask {
            nx: r.nx,
            ny: r.ny,
            on: r.data.iter().map(|v| *v >= at_least).collect(),
        }
    }

    pub fn get(&self, x: isize, y: isize) -> bool {
        x >= 0
            && y >= 0
            && (x as usize) < self.nx
            && (y as usize) < self.ny
            && self.on[y as usize * self.nx + x as usize]
    }

    /// Components of `value` cells (4-connected), each as its cell indices.
    fn components(&self, value: bool) -> Vec<Vec<usize>> {
        let mut seen = vec![false; self.on.len()];
        let mut out = Vec::new();
        for start in 0..self.on.len() {
            if seen[start] || self.on[start] != value {
                continue;
            }
            let mut comp = vec![start];
            seen[start] = true;
            let mut k = 0;
            while k < comp.len() {
                let i = comp[k];
                k += 1;
                let (x, y) = ((i % self.nx) as isize, (i / self.nx) as isize);
                for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                    let (xx, yy) = (x + dx, y + dy);
                    if xx < 0 || yy < 0 || xx as usize >= self.nx || yy as usize >= self.ny {
                        continue;
                    }
                    let j = yy as usize * self.nx + xx as usize;
                    if !seen[j] && self.on[j] == value {
                        seen[j] = true;
                        comp.push(j);
                    }
                }
            }
            out.push(comp);
        }
        out
    }

    /// Fill holes smaller than `max_cells` (noise inside a wide road would thin to a loop) and drop
    /// islands smaller than `min_cells` (a truck's one-off detour).
    pub fn clean(&mut self, max_hole_cells: usize, min_island_cells: usize) {
        for hole in self.components(false) {
            let touches_border = hole.iter().any(|&i| {
                let (x, y) = (i % self.nx, i / self.nx);
                x == 0 || y == 0 || x + 1 == self.nx || y + 1 == self.ny
            });
            if !touches_border && hole.len() < max_hole_cells {
                for i in hole {
                    self.on[i] = true;
                }
            }
        }
        for island in self.components(true) {
            if island.len() < min_island_cells {
                for i in island {
                    self.on[i] = false;
                }
            }
        }
    }

    /// The eight neighbours of cell `i`, clockwise from north (the order of `NEIGHBOURS`).
    fn ring(&self, i: usize) -> [bool; 8] {
        let (x, y) = ((i % self.nx) as isize, (i / self.nx) as isize);
        NEIGHBOURS.map(|(dx, dy)| self.get(x + dx, y + dy))
    }

    /// Zhang-Suen thinning (Zhang & Suen 1984, CACM 27(3)) to an 8-connected skeleton one cell wide,
    /// with the neighbour-count condition of Lü & Wang (1986, CACM 29(3)), 3 <= B <= 6, which keeps the
    /// plain algorithm from eating diagonal lines two cells thick away altogether.
    pub fn thin(&mut self) {
        let mut candidates: Vec<usize> = (0..self.on.len()).filter(|&i| self.on[i]).collect();
        loop {
            let mut changed = false;
            for pass in 0..2 {
                let mut remove = Vec::new();
                for &i in &candidates {
                    if !self.on[i] {
                        continue;
                    }
                    let p = self.ring(i);
                    let b = p.iter().filter(|v| **v).count();
                    if !(3..=6).contains(&b) {
                        continue;
                    }
                    let a = (0..8).filter(|&k| !p[k] && p[(k + 1) % 8]).count();
                    if a != 1 {
                        continue;
                    }
                    // p[0] = N (P2), p[2] = E (P4), p[4] = S (P6), p[6] = W (P8).
                    let ok = if pass == 0 {
                        !(p[2] && p[4] && (p[0] || p[6]))
                    } else {
                        !(p[0] && p[6] && (p[2] || p[4]))
                    };
                    if ok {
                        remove.push(i);
                    }
                }
                changed |= !remove.is_empty();
                for i in remove {
                    self.on[i] = false;
                }
            }
            candidates.retain(|&i| self.on[i]);
            if !changed {
                break;
            }
        }
        // Thinning leaves thick spots on diagonal staircases, where a cell has three or four
        // neighbours without being a junction. Remove every such cell whose removal keeps the topology
        // (its neighbours form one 8-connected group and one of its four sides is open), in place, so
        // that every line cell has two neighbours and only true junctions have more.
        loop {
            let mut changed = false;
            for &i in &candidates {
                if !self.on[i] {
                    continue;
                }
                let p = self.ring(i);
                let b = p.iter().filter(|v| **v).count();
                let open_side = [0usize, 2, 4, 6].iter().any(|&k| !p[k]);
                if b >= 3 && open_side && ring_groups(&p) == 1 {
                    self.on[i] = false;
                    changed = true;
                }
            }
            candidates.retain(|&i| self.on[i]);
            if !changed {
                break;
            }
        }
    }

    pub fn neighbours(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        let (x, y) = ((i % self.nx) as isize, (i / self.nx) as isize);
        NEIGHBOURS
            .iter()
            .filter(move |&&(dx, dy)| self.get(x + dx, y + dy))
            .map(move |&(dx, dy)| (y + dy) as usize * self.nx + (x + dx) as usize)
    }
}

/// 8-connected groups among a cell's neighbours (ring order of [`NEIGHBOURS`]): ring neighbours touch,
/// and so do two side neighbours around a corner (N and E touch even without NE).
fn ring_groups(p: &[bool; 8]) -> usize {
    let mut group = [usize::MAX; 8];
    let mut groups = 0;
    for start in 0..8 {
        if !p[start] || group[start] != usize::MAX {
            continue;
        }
        let mut stack = vec![start];
        group[start] = groups;
        while let Some(k) = stack.pop() {
            let mut next = vec![(k + 1) % 8, (k + 7) % 8];
            if k % 2 == 0 {
                next.extend([(k + 2) % 8, (k + 6) % 8]);
            }
            for j in next {
                if p[j] && group[j] == usize::MAX {
                    group[j] = groups;
                    stack.push(j);
                }
            }
        }
        groups += 1;
    }
    groups
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask(rows: &[&str]) -> Mask {
        // rows[0] is the top row (largest y).
        let ny = rows.len();
        let nx = rows[0].len();
        let mut on = vec![false; nx * ny];
        for (r, row) in rows.iter().enumerate() {
            for (x, ch) in row.chars().enumerate() {
                on[(ny - 1 - r) * nx + x] = ch == '#';
            }
        }
        Mask { nx, ny, on }
    }

    #[test]
    fn a_thick_bar_thins_to_a_one_cell_line() {
        let mut m = mask(&[
            "..............",
            ".############.",
            ".############.",
            ".############.",
            ".############.",
            ".############.",
            "..............",
        ]);
        m.thin();
        let on: Vec<usize> = (0..m.on.len()).filter(|&i| m.on[i]).collect();
        assert!(on.len() >= 6, "{on:?}");
        // One cell wide: every column holds at most one cell, and all sit on the middle row.
        for &i in &on {
            assert_eq!(i / m.nx, 3, "cell {i} off the centre row");
        }
        for &i in &on {
            assert!(m.neighbours(i).count() <= 2);
        }
    }

    #[test]
    fn a_diagonal_band_thins_to_a_line_whose_cells_have_two_neighbours() {
        let mut m = Mask {
            nx: 30,
            ny: 30,
            on: vec![false; 900],
        };
        for y in 0..30 {
            for x in 0..30 {
                let d = (x as f64 - y as f64 * 0.6 - 4.0).abs();
                if d < 2.5 && (3..27).contains(&y) {
                    m.on[y * 30 + x] = true;
                }
            }
        }
        m.thin();
        let on: Vec<usize> = (0..m.on.len()).filter(|&i| m.on[i]).collect();
        let ends = on.iter().filter(|&&i| m.neighbours(i).count() == 1).count();
        let junctions = on.iter().filter(|&&i| m.neighbours(i).count() > 2).count();
        assert_eq!((ends, junctions), (2, 0), "{} cells", on.len());
        // The line spans the band's 24 rows (ends may lose a cell or two, never the line).
        assert!(on.len() >= 22, "{} cells left", on.len());
    }

    #[test]
    fn small_holes_fill_and_small_islands_go() {
        let mut m = mask(&[
            "...........",
            ".#####.....",
            ".#.###...#.",
            ".#####.....",
            "...........",
        ]);
        m.clean(4, 3);
        assert!(m.get(2, 2), "hole filled");
        assert!(!m.get(9, 2), "island dropped");
    }

    #[test]
    fn blur_keeps_the_total_and_spreads() {
        let mut r = Raster {
            nx: 21,
            ny: 21,
            origin: (0, 0),
            cell_m: 1.0,
            data: vec![0.0; 441],
        };
        r.data[10 * 21 + 10] = 1.0;
        let b = r.blurred(1.5);
        let total: f32 = b.data.iter().sum();
        assert!((total - 1.0).abs() < 1e-4);
        assert!(b.data[10 * 21 + 12] > 0.0 && b.data[10 * 21 + 12] < b.data[10 * 21 + 10]);
        assert!((b.at(10.5, 10.5) - b.data[10 * 21 + 10]).abs() < 1e-6);
    }
}
