//! Linked cells plus a half Verlet list with a skin, stored as flat pair arrays in CSR order.
//!
//! Rows are built independently per particle and sorted by partner index, so the list depends
//! only on the positions, never on the thread count. Each pair carries its tangential history;
//! at a rebuild histories move to the new list by a merge on (i, j), which keeps a contact's
//! spring across rebuilds without any hash-map iteration. The transposed index (the pairs in
//! which a particle is the second member, in pair order) lets every particle sum its forces in a
//! fixed order without atomics.

use super::vec3::Vec3;

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NeighbourList {
    pub pair_first: Vec<u32>,
    pub pair_second: Vec<u32>,
    /// Elastic tangential force of each pair (zero when not touching).
    pub history: Vec<Vec3>,
    /// Pairs whose first member is i: `row_start[i]..row_start[i + 1]`.
    pub row_start: Vec<u32>,
    /// Pairs whose second member is i: `transposed_pairs[transposed_start[i]..transposed_start[i+1]]`.
    pub transposed_start: Vec<u32>,
    pub transposed_pairs: Vec<u32>,
    pub builds: u64,
}

impl NeighbourList {
    pub fn len(&self) -> usize {
        self.pair_first.len()
    }
    pub fn is_empty(&self) -> bool {
        self.pair_first.is_empty()
    }

    /// Rebuilds the list for cut-off r_i + r_j + skin, carrying histories of surviving pairs.
    /// With `group`, pairs of particles in the same group (members of one clump; `u32::MAX` =
    /// no group) are left out.
    pub fn rebuild(&mut self, positions: &[Vec3], radii: &[f64], skin: f64, group: Option<&[u32]>) {
        let n = positions.len();
        let grid = Grid::new(positions, radii, skin);
        let Grid { dims, .. } = grid;
        let cell_of = |p: &Vec3| grid.cell_of(p);
        let linear = |c: [usize; 3]| grid.linear(c);
        let n_cells = dims[0] * dims[1] * dims[2];
        let particle_cell: Vec<u32> =
            super::parallel::map_collect(n, |i| linear(cell_of(&positions[i])) as u32);
        let mut cell_start = vec![0u32; n_cells + 1];
        for &c in &particle_cell {
            cell_start[c as usize + 1] += 1;
        }
        for c in 0..n_cells {
            cell_start[c + 1] += cell_start[c];
        }
        let mut fill = cell_start.clone();
        let mut cell_members = vec![0u32; n];
        for (i, &c) in particle_cell.iter().enumerate() {
            cell_members[fill[c as usize] as usize] = i as u32;
            fill[c as usize] += 1;
        }

        // Each cell's members' positions and radii, in cell order: a grain's candidates are
        // then three contiguous runs per (y, z) row of cells (the x-neighbours are adjacent in
        // the linear order) read as a stream, not gathered from the particle arrays.
        let member_sphere: Vec<[f64; 4]> = super::parallel::map_collect(n, |k| {
            let j = cell_members[k] as usize;
            let q = positions[j];
            [q[0], q[1], q[2], radii[j]]
        });
        // Rows in fixed chunks of grains, each chunk's partners in one buffer: no allocation per
        // grain, and the same rows for any thread count. Each chunk also carries the histories
        // of its surviving pairs: both lists are sorted by (first, second), so the chunk's part
        // of the old list starts at its first grain.
        let (old_first, old_second, old_history) =
            (&self.pair_first, &self.pair_second, &self.history);
        let chunks: Vec<ChunkRows> = super::parallel::map_chunks(n, |range| {
            let mut partners = Vec::with_capacity(range.len() * 8);
            let mut row_len = Vec::with_capacity(range.len());
            let mut old = old_first.partition_point(|&f| (f as usize) < range.start);
            let mut history = Vec::with_capacity(range.len() * 8);
            for i in range {
                let p = positions[i];
                let c = cell_of(&p);
                let row_begin = partners.len();
                let (x_low, x_high) = (c[0].saturating_sub(1), (c[0] + 1).min(dims[0] - 1));
                for cz in c[2].saturating_sub(1)..=(c[2] + 1).min(dims[2] - 1) {
                    for cy in c[1].saturating_sub(1)..=(c[1] + 1).min(dims[1] - 1) {
                        let run = cell_start[linear([x_low, cy, cz])] as usize
                            ..cell_start[linear([x_high, cy, cz]) + 1] as usize;
                        for k in run {
                            let j = cell_members[k];
                            if (j as usize) <= i {
                                continue;
                            }
                            if let Some(g) = group {
                                if g[i] != u32::MAX && g[i] == g[j as usize] {
                                    continue;
                                }
                            }
                            let q = member_sphere[k];
                            let cutoff = radii[i] + q[3] + skin;
                            let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
                            if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < cutoff * cutoff {
                                partners.push(j);
                            }
                        }
                    }
                }
                partners[row_begin..].sort_unstable();
                row_len.push((partners.len() - row_begin) as u32);
                for &j in &partners[row_begin..] {
                    let key = (i as u32, j);
                    while old < old_first.len() && (old_first[old], old_second[old]) < key {
                        old += 1;
                    }
                    let carried = old < old_first.len() && (old_first[old], old_second[old]) == key;
                    history.push(if carried { old_history[old] } else { [0.0; 3] });
                }
            }
            ChunkRows {
                partners,
                row_len,
                history,
            }
        });

        let total: usize = chunks.iter().map(|c| c.partners.len()).sum();
        let mut pair_first = Vec::with_capacity(total);
        let mut pair_second = Vec::with_capacity(total);
        let mut history = Vec::with_capacity(total);
        let mut row_start = Vec::with_capacity(n + 1);
        row_start.push(0u32);
        let mut i = 0u32;
        for chunk in &chunks {
            pair_second.extend_from_slice(&chunk.partners);
            history.extend_from_slice(&chunk.history);
            for &len in &chunk.row_len {
                pair_first.extend(std::iter::repeat_n(i, len as usize));
                row_start.push(pair_first.len() as u32);
                i += 1;
            }
        }
        drop(chunks);
        let mut transposed_start = vec![0u32; n + 1];
        for &j in &pair_second {
            transposed_start[j as usize + 1] += 1;
        }
        for i in 0..n {
            transposed_start[i + 1] += transposed_start[i];
        }
        let mut fill = transposed_start.clone();
        let mut transposed_pairs = vec![0u32; total];
        for (p, &j) in pair_second.iter().enumerate() {
            transposed_pairs[fill[j as usize] as usize] = p as u32;
            fill[j as usize] += 1;
        }
        self.pair_first = pair_first;
        self.pair_second = pair_second;
        self.history = history;
        self.row_start = row_start;
        self.transposed_start = transposed_start;
        self.transposed_pairs = transposed_pairs;
        self.builds += 1;
    }

    /// Panics unless every index the force passes follow is in range for `n` particles: pair
    /// members below `n`, rows and transposed rows covering the pairs in order, transposed
    /// entries below the pair count. The passes index without bounds checks after this.
    pub fn check_indices(&self, n: usize) {
        let pairs = self.len();
        let rows_ok = |starts: &[u32]| {
            starts.len() == n + 1
                && starts[0] == 0
                && starts[n] as usize == pairs
                && starts.windows(2).all(|w| w[0] <= w[1])
        };
        assert!(
            self.pair_second.len() == pairs
                && self.history.len() == pairs
                && self.transposed_pairs.len() == pairs
                && rows_ok(&self.row_start)
                && rows_ok(&self.transposed_start)
                && self.pair_first.iter().all(|&i| (i as usize) < n)
                && self.pair_second.iter().all(|&j| (j as usize) < n)
                && self.transposed_pairs.iter().all(|&q| (q as usize) < pairs),
            "neighbour list inconsistent with {n} particles"
        );
    }

    /// Renumbers pairs after the particles were reordered: `new_index[old] = new`. A pair whose
    /// members swap order gets its history negated (it is the force on the first member), and
    /// the pairs are re-sorted so the next rebuild can merge them.
    pub fn permute(&mut self, new_index: &[u32]) {
        let mut entries: Vec<(u32, u32, Vec3)> = (0..self.len())
            .map(|p| {
                let a = new_index[self.pair_first[p] as usize];
                let b = new_index[self.pair_second[p] as usize];
                let h = self.history[p];
                if a < b {
                    (a, b, h)
                } else {
                    (b, a, [-h[0], -h[1], -h[2]])
                }
            })
            .collect();
        entries.sort_unstable_by_key(|e| (e.0, e.1));
        self.pair_first = entries.iter().map(|e| e.0).collect();
        self.pair_second = entries.iter().map(|e| e.1).collect();
        self.history = entries.iter().map(|e| e.2).collect();
        self.row_start.clear();
        self.transposed_start.clear();
        self.transposed_pairs.clear();
    }

    /// Renumbers pairs after particles were removed (`new_index[i]` = None for removed ones).
    /// Keeps the order, so rows stay sorted; the caller rebuilds before the next force pass.
    pub fn remap(&mut self, new_index: &[Option<u32>]) {
        let mut first = Vec::new();
        let mut second = Vec::new();
        let mut history = Vec::new();
        for p in 0..self.len() {
            if let (Some(a), Some(b)) = (
                new_index[self.pair_first[p] as usize],
                new_index[self.pair_second[p] as usize],
            ) {
                first.push(a);
                second.push(b);
                history.push(self.history[p]);
            }
        }
        self.pair_first = first;
        self.pair_second = second;
        self.history = history;
        self.row_start.clear();
        self.transposed_start.clear();
        self.transposed_pairs.clear();
    }
}

/// One chunk of grains' rows: their partners in row order, each row's length, and each pair's
/// history carried from the old list (zero for a new pair).
struct ChunkRows {
    partners: Vec<u32>,
    row_len: Vec<u32>,
    history: Vec<Vec3>,
}

/// The linked-cell grid: cells of side ≥ 2 r_max + skin over the particles' bounding box, at
/// most ~4 cells per particle even if a grain escaped far away.
struct Grid {
    low: Vec3,
    cell_size: f64,
    dims: [usize; 3],
}

impl Grid {
    fn new(positions: &[Vec3], radii: &[f64], skin: f64) -> Grid {
        let n = positions.len();
        let largest_radius = radii.iter().cloned().fold(0.0, f64::max);
        let mut cell_size = 2.0 * largest_radius + skin;
        let mut low = [f64::INFINITY; 3];
        let mut high = [f64::NEG_INFINITY; 3];
        for p in positions {
            for k in 0..3 {
                low[k] = low[k].min(p[k]);
                high[k] = high[k].max(p[k]);
            }
        }
        if n == 0 {
            low = [0.0; 3];
            high = [0.0; 3];
        }
        let mut dims = [1usize; 3];
        loop {
            let mut total = 1usize;
            for k in 0..3 {
                dims[k] = (((high[k] - low[k]) / cell_size).floor() as usize + 1).max(1);
                total = total.saturating_mul(dims[k]);
            }
            if total <= 4 * n.max(16) {
                break;
            }
            cell_size *= 1.5;
        }
        Grid {
            low,
            cell_size,
            dims,
        }
    }
    #[inline]
    fn cell_of(&self, p: &Vec3) -> [usize; 3] {
        let mut c = [0usize; 3];
        for k in 0..3 {
            c[k] = (((p[k] - self.low[k]) / self.cell_size) as usize).min(self.dims[k] - 1);
        }
        c
    }
    #[inline]
    fn linear(&self, c: [usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }
}

/// A cache-friendly order of the particles: by linked cell (z, then y, then x), ties by index.
/// Returns `new_index[old]`. Depends only on the positions.
pub fn spatial_order(positions: &[Vec3], radii: &[f64], skin: f64) -> Vec<u32> {
    let grid = Grid::new(positions, radii, skin);
    let mut keyed: Vec<(usize, u32)> = positions
        .iter()
        .enumerate()
        .map(|(i, p)| (grid.linear(grid.cell_of(p)), i as u32))
        .collect();
    keyed.sort_unstable();
    let mut new_index = vec![0u32; positions.len()];
    for (new, &(_, old)) in keyed.iter().enumerate() {
        new_index[old as usize] = new as u32;
    }
    new_index
}
