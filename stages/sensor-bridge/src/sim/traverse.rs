//! Exact traversal of the grid cells a planar ray crosses (Amanatides & Woo 1987).

/// One cell crossed by a ray: its row-major index and the distances (m, along the ray) at
/// which the ray enters and leaves it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Crossing {
    /// Row-major cell index, `row · width + col`.
    pub cell: usize,
    /// Distance (m) at which the ray enters the cell (0 for the cell holding the origin).
    pub t_in: f64,
    /// Distance (m) at which the ray leaves the cell.
    pub t_out: f64,
}

/// The cells a planar ray from `origin` along the unit direction `dir` crosses, in order,
/// until it leaves the map: the 2-D digital differential analyser of Amanatides & Woo,
/// "A fast voxel traversal algorithm for ray tracing", Eurographics 1987.
///
/// From the origin's cell, the walk steps into the column neighbour when the next vertical
/// grid line is nearer along the ray than the next horizontal one, and into the row neighbour
/// otherwise (so a ray through a grid corner visits the row neighbour first, then the diagonal
/// cell with a zero-length crossing). Each grid-line distance is computed directly from its
/// coordinate, `t = (line − origin) / dir`, rather than accumulated, so the distances carry no
/// accumulated rounding error.
///
/// An origin off the map gives an empty walk. O(1) per cell.
#[derive(Debug, Clone)]
pub(crate) struct GridWalk {
    width: usize,
    height: usize,
    resolution_m: f64,
    origin: [f64; 2],
    dir: [f64; 2],
    col: isize,
    row: isize,
    step: [isize; 2],
    t_next: [f64; 2],
    t: f64,
    done: bool,
}

impl GridWalk {
    /// Starts a walk on a `width × height` grid of `resolution_m` cells whose corner is the
    /// map-frame origin. `dir` should have unit length (distances are then in metres).
    pub(crate) fn new(
        width: usize,
        height: usize,
        resolution_m: f64,
        origin: [f64; 2],
        dir: [f64; 2],
    ) -> GridWalk {
        let col = (origin[0] / resolution_m).floor();
        let row = (origin[1] / resolution_m).floor();
        let inside = col >= 0.0 && row >= 0.0 && col < width as f64 && row < height as f64;
        let (col, row) = if inside {
            (col as isize, row as isize)
        } else {
            (0, 0)
        };
        let mut walk = GridWalk {
            width,
            height,
            resolution_m,
            origin,
            dir,
            col,
            row,
            step: [sign(dir[0]), sign(dir[1])],
            t_next: [f64::INFINITY; 2],
            t: 0.0,
            done: !(inside && dir[0].is_finite() && dir[1].is_finite()),
        };
        walk.t_next = [walk.next_line(0), walk.next_line(1)];
        walk
    }

    /// Distance along the ray to the next grid line of axis `axis` (0: a column boundary,
    /// 1: a row boundary), or infinity if the ray runs parallel to it.
    fn next_line(&self, axis: usize) -> f64 {
        let index = if axis == 0 { self.col } else { self.row };
        let line = match self.step[axis] {
            1 => index + 1,
            -1 => index,
            _ => return f64::INFINITY,
        };
        (line as f64 * self.resolution_m - self.origin[axis]) / self.dir[axis]
    }
}

fn sign(x: f64) -> isize {
    if x > 0.0 {
        1
    } else if x < 0.0 {
        -1
    } else {
        0
    }
}

impl Iterator for GridWalk {
    type Item = Crossing;

    fn next(&mut self) -> Option<Crossing> {
        if self.done {
            return None;
        }
        let cell = self.row as usize * self.width + self.col as usize;
        let t_in = self.t;
        let axis = if self.t_next[0] < self.t_next[1] { 0 } else { 1 };
        let t_out = self.t_next[axis];
        if !t_out.is_finite() {
            self.done = true; // zero direction: only the origin's cell
        } else if axis == 0 {
            self.col += self.step[0];
            self.done = self.col < 0 || self.col >= self.width as isize;
            self.t_next[0] = self.next_line(0);
        } else {
            self.row += self.step[1];
            self.done = self.row < 0 || self.row >= self.height as isize;
            self.t_next[1] = self.next_line(1);
        }
        self.t = t_out;
        Some(Crossing { cell, t_in, t_out })
    }
}
