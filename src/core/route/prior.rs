//! The prior map under the rolling layer (`[route] map`): a map_server map, resampled once to
//! the route grid's cells and turned into a clearance field. The map frame is taken as the
//! odom frame (true in simulation, where both are the world frame; on a robot the map→odom
//! transform will come over TF, issue 14).
//!
//! The planner combines the two layers per plan: clearance = min(map clearance, clearance of
//! what the lidar has seen), which is the clearance of the union of both obstacle sets. So an
//! obstacle the map lacks counts as soon as the lidar sees it, and a lidar ray through a map
//! cell never clears it: the rolling layer holds only what the lidar saw, the map stays as it
//! was loaded. Outside the map, unknown space is free as without one.

use e2enav_planning::map_server::OccupancyGrid;
use e2enav_planning::{clearance_from_occupancy, NavGrid};

use super::RouteConfig;

/// A prior map on the route grid's cells (allocated once, at start-up).
#[derive(Debug, Clone)]
pub struct PriorMap {
    pub resolution: f64,
    /// Odom-frame corner of cell (0, 0): also the anchor of the rolling window's cells, so
    /// the two layers share one lattice.
    pub origin: [f64; 2],
    pub width: usize,
    pub height: usize,
    /// Map obstacles, row-major, row 0 at `origin[1]` (for plots and tests).
    pub occupied: Vec<bool>,
    /// Clearance (m) from the map's obstacles at each cell centre, capped at [`NavGrid::CAP`].
    pub clearance: Vec<f32>,
}

impl PriorMap {
    /// Resample `map` to `cfg.resolution_m` (a route cell is occupied where any map cell it
    /// overlaps is: conservative when the map is coarser or finer) and compute its clearance.
    pub fn new(map: &OccupancyGrid, cfg: &RouteConfig) -> Self {
        let res = cfg.resolution_m;
        let (lo, hi) = map.bounds();
        let width = ((hi.x - lo.x) / res - 1e-9).ceil().max(1.0) as usize;
        let height = ((hi.y - lo.y) / res - 1e-9).ceil().max(1.0) as usize;
        let mut occupied = vec![false; width * height];
        // Overlap by more than a hair: neighbours that only share an edge do not count.
        let eps = 1e-6 * res.min(map.resolution);
        for row in 0..map.height {
            for col in 0..map.width {
                if !map.occupied[row * map.width + col] {
                    continue;
                }
                let (x0, y0) = (col as f64 * map.resolution, row as f64 * map.resolution);
                let (x1, y1) = (x0 + map.resolution, y0 + map.resolution);
                let c0 = ((x0 + eps) / res).floor() as usize;
                let c1 = (((x1 - eps) / res).floor() as usize).min(width - 1);
                let r0 = ((y0 + eps) / res).floor() as usize;
                let r1 = (((y1 - eps) / res).floor() as usize).min(height - 1);
                for r in r0..=r1 {
                    for c in c0..=c1 {
                        occupied[r * width + c] = true;
                    }
                }
            }
        }
        let clearance = clearance_from_occupancy(&occupied, width, height, res, NavGrid::CAP);
        Self { resolution: res, origin: [lo.x, lo.y], width, height, occupied, clearance }
    }

    pub fn is_occupied(&self, x: f64, y: f64) -> bool {
        let c = ((x - self.origin[0]) / self.resolution).floor();
        let r = ((y - self.origin[1]) / self.resolution).floor();
        c >= 0.0 && r >= 0.0 && (c as usize) < self.width && (r as usize) < self.height && self.occupied[r as usize * self.width + c as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use e2enav_planning::Vec2;

    #[test]
    fn resampling_keeps_every_obstacle_and_no_more() {
        // 0.1 m map cells onto 0.05 m route cells: each occupied cell becomes 2 × 2.
        let mut occ = vec![false; 4 * 3];
        occ[4 + 1] = true; // column 1, row 1
        let map = OccupancyGrid { resolution: 0.1, origin: Vec2::new(2.0, -1.0), width: 4, height: 3, occupied: occ };
        let cfg = RouteConfig { resolution_m: 0.05, ..RouteConfig::default() };
        let p = PriorMap::new(&map, &cfg);
        assert_eq!((p.width, p.height, p.origin), (8, 6, [2.0, -1.0]));
        assert_eq!(p.occupied.iter().filter(|&&o| o).count(), 4);
        assert!(p.is_occupied(2.11, -0.89) && p.is_occupied(2.19, -0.81) && !p.is_occupied(2.21, -0.85) && !p.is_occupied(2.05, -0.85));
        // The clearance field is the distance transform of those cells.
        let at = |x: f64, y: f64| p.clearance[(((y - p.origin[1]) / 0.05) as usize) * p.width + ((x - p.origin[0]) / 0.05) as usize];
        assert_eq!(at(2.125, -0.875), 0.0);
        assert!((at(2.33, -0.875) - 0.125).abs() < 1e-6, "{}", at(2.33, -0.875));
        // Coarser route cells than map cells: one 0.1 m map cell marks the 0.25 m cell it lies in.
        let coarse = PriorMap::new(&map, &RouteConfig { resolution_m: 0.25, ..RouteConfig::default() });
        assert_eq!((coarse.width, coarse.height), (2, 2));
        assert_eq!(coarse.occupied, vec![true, false, false, false]);
    }
}
