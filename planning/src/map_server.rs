//! ROS map_server maps (a YAML file and its PGM/PNG image): one reader and one writer, shared
//! by the simulator's map worlds, `sim_bridge export-map` and the route layer's prior map.
//!
//! Reading follows map_server's `trinary`/`scale` modes: a pixel's occupancy probability is
//! `(255 − v) / 255` (`v / 255` with `negate: 1`), a cell is occupied above `occupied_thresh`;
//! everything else (free and unknown) counts as free, as the route layer treats unknown space.
//! Writing gives map_saver's layout: occupied 0, free 254, a binary PGM (P5) beside the YAML.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::Vec2;

/// Maps larger than this many cells are refused (16 M cells: 200 m × 200 m at 5 cm).
pub const MAX_CELLS: usize = 16_000_000;

#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("map {path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("cannot write map {path}: {message}")]
    Write { path: PathBuf, message: String },
}

/// An occupancy grid: `occupied[row * width + col]`, row 0 at the bottom (y = `origin.y`),
/// `origin` the lower-left corner of cell (0, 0) in the map frame.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGrid {
    pub resolution: f64,
    pub origin: Vec2,
    pub width: usize,
    pub height: usize,
    pub occupied: Vec<bool>,
}

#[derive(Debug, Deserialize, Serialize)]
struct MapYaml {
    image: PathBuf,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    mode: Option<String>,
    resolution: f64,
    origin: Vec<f64>,
    #[serde(default)]
    negate: i32,
    occupied_thresh: f64,
    #[serde(default = "default_free")]
    free_thresh: f64,
}

fn default_free() -> f64 {
    0.196
}

impl OccupancyGrid {
    /// A grid over [lo, hi] at `resolution` whose cell is occupied where `occupied(centre)`.
    pub fn rasterise(lo: Vec2, hi: Vec2, resolution: f64, occupied: impl Fn(Vec2) -> bool) -> Self {
        let width = ((hi.x - lo.x) / resolution).ceil().max(1.0) as usize;
        let height = ((hi.y - lo.y) / resolution).ceil().max(1.0) as usize;
        let mut cells = vec![false; width * height];
        for row in 0..height {
            for col in 0..width {
                cells[row * width + col] = occupied(lo + Vec2::new((col as f64 + 0.5) * resolution, (row as f64 + 0.5) * resolution));
            }
        }
        Self { resolution, origin: lo, width, height, occupied: cells }
    }

    /// Load a map_server YAML and its image. Errors name the file, the field and what was
    /// expected.
    pub fn load(yaml_path: &Path) -> Result<Self, MapError> {
        let err = |m: String| MapError::Invalid { path: yaml_path.to_path_buf(), message: m };
        let text = std::fs::read_to_string(yaml_path).map_err(|e| err(format!("cannot read: {e}")))?;
        let raw: MapYaml = serde_norway::from_str(&text).map_err(|e| err(format!("bad YAML: {e}")))?;
        if !(raw.resolution.is_finite() && raw.resolution > 0.0) {
            return Err(err(format!("field `resolution` must be > 0, got {}", raw.resolution)));
        }
        if raw.origin.len() != 3 || raw.origin.iter().any(|v| !v.is_finite()) {
            return Err(err(format!("field `origin` must be [x, y, yaw] with finite values, got {:?}", raw.origin)));
        }
        if raw.origin[2] != 0.0 {
            return Err(err(format!("field `origin`: yaw must be 0 (rotated maps are not supported), got {}", raw.origin[2])));
        }
        if let Some(m) = raw.mode.as_deref().filter(|m| !matches!(*m, "trinary" | "scale")) {
            return Err(err(format!("field `mode` must be trinary or scale, got {m:?}")));
        }
        if !matches!(raw.negate, 0 | 1) {
            return Err(err(format!("field `negate` must be 0 or 1, got {}", raw.negate)));
        }
        for (field, v) in [("occupied_thresh", raw.occupied_thresh), ("free_thresh", raw.free_thresh)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(err(format!("field `{field}` must be in [0, 1], got {v}")));
            }
        }
        let img_path = yaml_path.parent().unwrap_or(Path::new(".")).join(&raw.image);
        let img = image::open(&img_path).map_err(|e| err(format!("field `image`: cannot decode {}: {e}", img_path.display())))?.to_luma8();
        let (width, height) = (img.width() as usize, img.height() as usize);
        if width == 0 || height == 0 || width * height > MAX_CELLS {
            return Err(err(format!("field `image`: {} has unusable size {width}×{height} (expected 1 to {MAX_CELLS} cells)", img_path.display())));
        }
        let mut occupied = vec![false; width * height];
        for (x, y, p) in img.enumerate_pixels() {
            let v = p.0[0] as f64 / 255.0;
            let occ = if raw.negate != 0 { v } else { 1.0 - v };
            // Image row 0 is the top of the map; grid row 0 is the bottom.
            let row = height - 1 - y as usize;
            occupied[row * width + x as usize] = occ > raw.occupied_thresh;
        }
        Ok(Self { resolution: raw.resolution, origin: Vec2::new(raw.origin[0], raw.origin[1]), width, height, occupied })
    }

    /// Write map_saver's layout: `yaml_path` and a binary PGM of the same stem beside it.
    pub fn write(&self, yaml_path: &Path) -> Result<(), MapError> {
        let err = |p: &Path, m: String| MapError::Write { path: p.to_path_buf(), message: m };
        let stem = yaml_path.file_stem().filter(|s| !s.is_empty()).ok_or_else(|| err(yaml_path, "expected a file name such as map.yaml".into()))?;
        let pgm_name = PathBuf::from(stem).with_extension("pgm");
        let pgm = yaml_path.with_file_name(&pgm_name);
        if let Some(dir) = yaml_path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| err(dir, e.to_string()))?;
        }
        let mut pixels = vec![0u8; self.width * self.height];
        for row in 0..self.height {
            for col in 0..self.width {
                pixels[(self.height - 1 - row) * self.width + col] = if self.occupied[row * self.width + col] { 0 } else { 254 };
            }
        }
        let file = std::fs::File::create(&pgm).map_err(|e| err(&pgm, e.to_string()))?;
        let encoder = image::codecs::pnm::PnmEncoder::new(std::io::BufWriter::new(file)).with_subtype(image::codecs::pnm::PnmSubtype::Graymap(image::codecs::pnm::SampleEncoding::Binary));
        image::ImageEncoder::write_image(encoder, &pixels, self.width as u32, self.height as u32, image::ExtendedColorType::L8).map_err(|e| err(&pgm, e.to_string()))?;
        let yaml = MapYaml { image: pgm_name, mode: Some("trinary".into()), resolution: self.resolution, origin: vec![self.origin.x, self.origin.y, 0.0], negate: 0, occupied_thresh: 0.65, free_thresh: 0.25 };
        let text = serde_norway::to_string(&yaml).map_err(|e| err(yaml_path, e.to_string()))?;
        std::fs::write(yaml_path, text).map_err(|e| err(yaml_path, e.to_string()))
    }

    pub fn is_occupied_cell(&self, col: i64, row: i64) -> bool {
        col >= 0 && row >= 0 && (col as usize) < self.width && (row as usize) < self.height && self.occupied[row as usize * self.width + col as usize]
    }

    /// The (column, row) of the cell holding `p` (may lie outside the grid).
    pub fn cell_of(&self, p: Vec2) -> (i64, i64) {
        (((p.x - self.origin.x) / self.resolution).floor() as i64, ((p.y - self.origin.y) / self.resolution).floor() as i64)
    }

    /// Exact ray cast against the occupied cells' squares (Amanatides–Woo traversal).
    pub fn ray_hit(&self, origin: Vec2, dir: Vec2, max: f64) -> Option<f64> {
        let (mut cx, mut cy) = self.cell_of(origin);
        if self.is_occupied_cell(cx, cy) {
            return Some(0.0);
        }
        let r = self.resolution;
        let step_x = if dir.x > 0.0 { 1 } else { -1 };
        let step_y = if dir.y > 0.0 { 1 } else { -1 };
        let next_bx = self.origin.x + (cx + if dir.x > 0.0 { 1 } else { 0 }) as f64 * r;
        let next_by = self.origin.y + (cy + if dir.y > 0.0 { 1 } else { 0 }) as f64 * r;
        let mut t_max_x = if dir.x.abs() > 1e-12 { (next_bx - origin.x) / dir.x } else { f64::INFINITY };
        let mut t_max_y = if dir.y.abs() > 1e-12 { (next_by - origin.y) / dir.y } else { f64::INFINITY };
        let t_dx = if dir.x.abs() > 1e-12 { r / dir.x.abs() } else { f64::INFINITY };
        let t_dy = if dir.y.abs() > 1e-12 { r / dir.y.abs() } else { f64::INFINITY };
        loop {
            let t = if t_max_x < t_max_y {
                cx += step_x;
                let t = t_max_x;
                t_max_x += t_dx;
                t
            } else {
                cy += step_y;
                let t = t_max_y;
                t_max_y += t_dy;
                t
            };
            if t > max {
                return None;
            }
            if cx < -1 || cy < -1 || cx > self.width as i64 || cy > self.height as i64 {
                return None;
            }
            if self.is_occupied_cell(cx, cy) {
                return Some(t);
            }
        }
    }

    /// Exact distance from `p` to the nearest occupied square within `search` metres
    /// (returns `search` when none is that close).
    pub fn distance(&self, p: Vec2, search: f64) -> f64 {
        let (cx, cy) = self.cell_of(p);
        let n = (search / self.resolution).ceil() as i64 + 1;
        let mut best = search;
        for row in (cy - n)..=(cy + n) {
            for col in (cx - n)..=(cx + n) {
                if !self.is_occupied_cell(col, row) {
                    continue;
                }
                let x0 = self.origin.x + col as f64 * self.resolution;
                let y0 = self.origin.y + row as f64 * self.resolution;
                let dx = (x0 - p.x).max(0.0).max(p.x - (x0 + self.resolution));
                let dy = (y0 - p.y).max(0.0).max(p.y - (y0 + self.resolution));
                best = best.min((dx * dx + dy * dy).sqrt());
            }
        }
        best
    }

    /// Lower-left and upper-right corners in the map frame.
    pub fn bounds(&self) -> (Vec2, Vec2) {
        (self.origin, self.origin + Vec2::new(self.width as f64, self.height as f64) * self.resolution)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("e2enav_planning_{tag}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_written_map_loads_back_cell_for_cell() {
        let d = temp("roundtrip");
        // 7 × 5 cells, an L of obstacles and one lone cell; origin off zero.
        let (w, h) = (7, 5);
        let mut occupied = vec![false; w * h];
        occupied[..5].fill(true); // bottom row
        for r in 0..4 {
            occupied[r * w] = true; // left column
        }
        occupied[3 * w + 5] = true;
        let map = OccupancyGrid { resolution: 0.1, origin: Vec2::new(-1.5, 2.25), width: w, height: h, occupied };
        let yaml = d.join("sub/room.yaml");
        map.write(&yaml).unwrap();
        let pgm = std::fs::read(d.join("sub/room.pgm")).unwrap();
        assert!(pgm.starts_with(b"P5"), "map_server's binary PGM");
        assert_eq!(OccupancyGrid::load(&yaml).unwrap(), map);
        // The image is upside down relative to the grid: its last row holds the bottom row.
        let px = image::open(d.join("sub/room.pgm")).unwrap().to_luma8();
        assert_eq!((px.get_pixel(0, 4).0[0], px.get_pixel(6, 4).0[0], px.get_pixel(5, 1).0[0]), (0, 254, 0));
        let text = std::fs::read_to_string(&yaml).unwrap();
        assert!(text.contains("image: room.pgm") && text.contains("resolution: 0.1"), "{text}");
        // Rasterised from a predicate, at cell centres.
        let g = OccupancyGrid::rasterise(Vec2::zeros(), Vec2::new(1.0, 0.5), 0.25, |p| p.x > 0.5);
        assert_eq!((g.width, g.height), (4, 2));
        assert_eq!(g.occupied, vec![false, false, true, true, false, false, true, true]);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn bad_maps_name_the_file_the_field_and_what_was_expected() {
        let d = temp("bad");
        OccupancyGrid { resolution: 0.05, origin: Vec2::zeros(), width: 4, height: 3, occupied: vec![false; 12] }.write(&d.join("ok.yaml")).unwrap();
        std::fs::write(d.join("cut.pgm"), b"P5\n40 40\n255\n\x00\x00\x00").unwrap();
        let yaml = d.join("m.yaml");
        let cases = [
            ("image: ok.pgm\nresolution: 0\norigin: [0, 0, 0]\noccupied_thresh: 0.65\n", "field `resolution` must be > 0"),
            ("image: ok.pgm\nresolution: 0.05\norigin: [0, 0]\noccupied_thresh: 0.65\n", "field `origin` must be [x, y, yaw]"),
            ("image: ok.pgm\nresolution: 0.05\norigin: [0, 0, 0.5]\noccupied_thresh: 0.65\n", "yaw must be 0"),
            ("image: ok.pgm\nmode: raw\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 0.65\n", "field `mode`"),
            ("image: ok.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 2\noccupied_thresh: 0.65\n", "field `negate`"),
            ("image: ok.pgm\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 1.5\n", "field `occupied_thresh`"),
            ("image: cut.pgm\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 0.65\n", "field `image`: cannot decode"),
            ("image: nope.pgm\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 0.65\n", "nope.pgm"),
            ("resolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 0.65\n", "missing field `image`"),
            ("image: [unclosed\n", "bad YAML"),
        ];
        for (text, want) in cases {
            std::fs::write(&yaml, text).unwrap();
            let e = OccupancyGrid::load(&yaml).unwrap_err().to_string();
            assert!(e.contains("m.yaml") && e.contains(want), "{text:?}: {e}");
        }
        let e = OccupancyGrid::load(&d.join("absent.yaml")).unwrap_err().to_string();
        assert!(e.contains("absent.yaml") && e.contains("cannot read"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
