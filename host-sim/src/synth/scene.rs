//! Scene generation: a 2.5D heightfield (terrain, buildings, trees) with a material per node.
//!
//! World frame: X east, Y north, Z up, metres. The heightfield stores heights at nodes
//! `(x0 + i * cell, y0 + j * cell)` and is interpolated bilinearly; every surface the cameras see
//! from near-nadir (roofs, facades, crowns, ground, water) is 2.5D, so this is exact geometry up
//! to one cell of wall slope.

use super::noise::{fbm, Rng};

/// Surface materials (stored per heightfield node).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Material {
    /// Grass and meadows.
    Grass = 0,
    /// Cultivated field with crop rows.
    Field = 1,
    /// Bare soil.
    Soil = 2,
    /// Asphalt road.
    Road = 3,
    /// Paved plaza / parking lot (low texture).
    Plaza = 4,
    /// Water surface (flat, very low texture).
    Water = 5,
    /// Flat roof (low texture).
    RoofFlat = 6,
    /// Pitched (gable) roof.
    RoofPitched = 7,
    /// Tree crown.
    Tree = 8,
    /// Car body on a road or parking lot.
    Car = 9,
}

impl Material {
    /// The material for a stored code (unknown codes read as grass).
    pub fn from_code(c: u8) -> Material {
        match c {
            1 => Material::Field,
            2 => Material::Soil,
            3 => Material::Road,
            4 => Material::Plaza,
            5 => Material::Water,
            6 => Material::RoofFlat,
            7 => Material::RoofPitched,
            8 => Material::Tree,
            9 => Material::Car,
            _ => Material::Grass,
        }
    }
}

/// Side of a block of nodes in the max-height acceleration grid.
pub const BLOCK: usize = 16;

/// A generated scene.
#[derive(Debug, Clone)]
pub struct Scene {
    /// World x of node column 0.
    pub x0: f64,
    /// World y of node row 0.
    pub y0: f64,
    /// Node spacing (metres).
    pub cell: f64,
    /// Node columns.
    pub nx: usize,
    /// Node rows.
    pub ny: usize,
    /// Heights (metres), `nx * ny`, row-major in y.
    pub height: Vec<f32>,
    /// Material codes per node.
    pub material: Vec<u8>,
    /// Object id per node (building / tree / patch), for per-object colour variation.
    pub object: Vec<u16>,
    /// Max height per block, dilated by one node on each side (ray-march skipping).
    pub block_max: Vec<f32>,
    /// Block columns.
    pub bx: usize,
    /// Block rows.
    pub by: usize,
    /// Lowest height.
    pub h_min: f64,
    /// Highest height.
    pub h_max: f64,
    /// Unit vector towards the sun.
    pub sun: [f64; 3],
    /// Texture seed.
    pub seed: u64,
}

/// What the generator should cover.
#[derive(Debug, Clone, Copy)]
pub struct SceneBounds {
    /// West edge (m).
    pub x_min: f64,
    /// East edge (m).
    pub x_max: f64,
    /// South edge (m).
    pub y_min: f64,
    /// North edge (m).
    pub y_max: f64,
    /// Node spacing (m).
    pub cell: f64,
}

impl Scene {
    /// The node index of column `i`, row `j` (clamped into the grid).
    #[inline]
    pub fn node(&self, i: i64, j: i64) -> usize {
        let i = i.clamp(0, self.nx as i64 - 1) as usize;
        let j = j.clamp(0, self.ny as i64 - 1) as usize;
        j * self.nx + i
    }

    /// Is world `(x, y)` inside the grid?
    #[inline]
    pub fn contains(&self, x: f64, y: f64) -> bool {
        let gx = (x - self.x0) / self.cell;
        let gy = (y - self.y0) / self.cell;
        gx >= 0.0 && gy >= 0.0 && gx <= (self.nx - 1) as f64 && gy <= (self.ny - 1) as f64
    }

    /// Bilinear height at world `(x, y)`.
    #[inline]
    pub fn height_at(&self, x: f64, y: f64) -> f64 {
        let gx = (x - self.x0) / self.cell;
        let gy = (y - self.y0) / self.cell;
        let (fx, fy) = (gx.floor(), gy.floor());
        let (i, j) = (fx as i64, fy as i64);
        let (tx, ty) = (gx - fx, gy - fy);
        let h = |a: i64, b: i64| f64::from(self.height[self.node(a, b)]);
        let top = h(i, j) + (h(i + 1, j) - h(i, j)) * tx;
        let bot = h(i, j + 1) + (h(i + 1, j + 1) - h(i, j + 1)) * tx;
        top + (bot - top) * ty
    }

    /// Upward unit surface normal of the bilinear heightfield at `(x, y)` (central differences
    /// over one cell).
    pub fn normal_at(&self, x: f64, y: f64) -> [f64; 3] {
        let e = self.cell * 0.5;
        let dx = (self.height_at(x + e, y) - self.height_at(x - e, y)) / (2.0 * e);
        let dy = (self.height_at(x, y + e) - self.height_at(x, y - e)) / (2.0 * e);
        let n = (dx * dx + dy * dy + 1.0).sqrt();
        [-dx / n, -dy / n, 1.0 / n]
    }

    /// The nearest node's index.
    #[inline]
    pub fn nearest(&self, x: f64, y: f64) -> usize {
        let i = ((x - self.x0) / self.cell).round() as i64;
        let j = ((y - self.y0) / self.cell).round() as i64;
        self.node(i, j)
    }

    /// Block max height for world `(x, y)`, and the block's world bounds
    /// `(x_lo, x_hi, y_lo, y_hi)`.
    #[inline]
    pub fn block_at(&self, x: f64, y: f64) -> (f64, [f64; 4]) {
        let side = BLOCK as f64 * self.cell;
        let bi = (((x - self.x0) / side).floor() as i64).clamp(0, self.bx as i64 - 1);
        let bj = (((y - self.y0) / side).floor() as i64).clamp(0, self.by as i64 - 1);
        let m = f64::from(self.block_max[bj as usize * self.bx + bi as usize]);
        let xl = self.x0 + bi as f64 * side;
        let yl = self.y0 + bj as f64 * side;
        (m, [xl, xl + side, yl, yl + side])
    }

    fn rebuild_acceleration(&mut self) {
        self.bx = self.nx.div_ceil(BLOCK);
        self.by = self.ny.div_ceil(BLOCK);
        self.block_max = vec![f32::MIN; self.bx * self.by];
        for bj in 0..self.by {
            for bi in 0..self.bx {
                let i0 = (bi * BLOCK).saturating_sub(1);
                let j0 = (bj * BLOCK).saturating_sub(1);
                let i1 = ((bi + 1) * BLOCK + 1).min(self.nx - 1);
                let j1 = ((bj + 1) * BLOCK + 1).min(self.ny - 1);
                let mut m = f32::MIN;
                for j in j0..=j1 {
                    for &h in &self.height[j * self.nx + i0..=j * self.nx + i1] {
                        m = m.max(h);
                    }
                }
                self.block_max[bj * self.bx + bi] = m;
            }
        }
        let (lo, hi) = self
            .height
            .iter()
            .fold((f32::MAX, f32::MIN), |(lo, hi), &h| (lo.min(h), hi.max(h)));
        self.h_min = f64::from(lo);
        self.h_max = f64::from(hi);
    }
}

/// An oriented rectangle: centre, unit axis `u` (long side), half extents along `u` and its
/// perpendicular `v`.
#[derive(Debug, Clone, Copy)]
struct Rect {
    cx: f64,
    cy: f64,
    ux: f64,
    uy: f64,
    half_u: f64,
    half_v: f64,
}

impl Rect {
    /// Local coordinates `(a, b)` of world `(x, y)` along u and v.
    fn local(&self, x: f64, y: f64) -> (f64, f64) {
        let (dx, dy) = (x - self.cx, y - self.cy);
        (dx * self.ux + dy * self.uy, -dx * self.uy + dy * self.ux)
    }

    fn bbox(&self) -> (f64, f64, f64, f64) {
        let ex = self.half_u * self.ux.abs() + self.half_v * self.uy.abs();
        let ey = self.half_u * self.uy.abs() + self.half_v * self.ux.abs();
        (self.cx - ex, self.cx + ex, self.cy - ey, self.cy + ey)
    }
}

/// Generates a scene covering `bounds` from `seed`.
///
/// Composition (all drawn from the seed): smooth terrain relief (10-40 m amplitude), an urban density that
/// sets how many buildings (3-80 m, flat or gable roofs) stand on oriented blocks, 1-3 roads with
/// centre markings, possibly a river or pond, plazas, fields with crop rows, forest patches,
/// tree rows and single trees (round crowns and cones), and a sun 35-65 degrees high.
pub fn generate(bounds: &SceneBounds, seed: u64) -> Scene {
    let mut rng = Rng::new(seed);
    let cell = bounds.cell;
    let nx = ((bounds.x_max - bounds.x_min) / cell).ceil() as usize + 1;
    let ny = ((bounds.y_max - bounds.y_min) / cell).ceil() as usize + 1;
    let (x0, y0) = (bounds.x_min, bounds.y_min);
    let wx = |i: usize| x0 + i as f64 * cell;
    let wy = |j: usize| y0 + j as f64 * cell;

    // Terrain.
    let relief = rng.range(10.0, 40.0);
    let relief_scale = rng.range(60.0, 160.0);
    let (slope_x, slope_y) = (rng.range(-0.03, 0.03), rng.range(-0.03, 0.03));
    let terrain_seed = rng.next_u64();
    let terrain = |x: f64, y: f64| {
        relief * fbm(terrain_seed, x / relief_scale, y / relief_scale, 4)
            + slope_x * x
            + slope_y * y
    };
    // Ground cover: fields, soil and grass by low-frequency noise (rows in parallel).
    let cover_seed = rng.next_u64();
    let field_bias = rng.range(-0.3, 0.3);
    let mut ground = vec![(0f32, Material::Grass as u8, 0u16); nx * ny];
    super::par::for_rows(&mut ground, nx, |j, row| {
        for (i, node) in row.iter_mut().enumerate() {
            let (x, y) = (wx(i), wy(j));
            let c = fbm(cover_seed, x / 60.0, y / 60.0, 3) + field_bias;
            let cover = if c > 0.25 {
                Material::Field
            } else if c < -0.45 {
                Material::Soil
            } else {
                Material::Grass
            };
            // Fields are parcels: the object id changes the crop direction and tint.
            let parcel = ((x / 40.0).floor() as i64 * 31 + (y / 40.0).floor() as i64 * 17)
                .rem_euclid(997) as u16;
            *node = (terrain(x, y) as f32, cover as u8, parcel);
        }
    });
    let mut height: Vec<f32> = ground.iter().map(|g| g.0).collect();
    let mut material: Vec<u8> = ground.iter().map(|g| g.1).collect();
    let mut object: Vec<u16> = ground.iter().map(|g| g.2).collect();
    drop(ground);

    let mut next_object: u16 = 1000;
    let grid_angle = rng.range(0.0, std::f64::consts::PI);
    let (gux, guy) = (grid_angle.cos(), grid_angle.sin());

    // Water: a river band or a pond, flat at a level below the surrounding terrain.
    let water_kind = rng.unit();
    if water_kind < 0.55 {
        let along_x = rng.chance(0.5);
        let centre = if along_x {
            rng.range(bounds.y_min, bounds.y_max)
        } else {
            rng.range(bounds.x_min, bounds.x_max)
        };
        let width = rng.range(8.0, 25.0);
        let (amp, wl, phase) = (
            rng.range(3.0, 15.0),
            rng.range(60.0, 200.0),
            rng.range(0.0, 6.3),
        );
        let mut cells = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                let (x, y) = (wx(i), wy(j));
                let (s, t) = if along_x { (x, y) } else { (y, x) };
                let c = centre + amp * (s / wl + phase).sin();
                if (t - c).abs() < width * 0.5 {
                    cells.push(j * nx + i);
                }
            }
        }
        flood(&mut height, &mut material, &cells);
    } else if water_kind < 0.8 {
        let (cx, cy) = (
            rng.range(bounds.x_min, bounds.x_max),
            rng.range(bounds.y_min, bounds.y_max),
        );
        let (ra, rb) = (rng.range(8.0, 30.0), rng.range(6.0, 20.0));
        let mut cells = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                let (dx, dy) = ((wx(i) - cx) / ra, (wy(j) - cy) / rb);
                if dx * dx + dy * dy < 1.0 {
                    cells.push(j * nx + i);
                }
            }
        }
        flood(&mut height, &mut material, &cells);
    }

    // Roads along the block grid, with a dashed centre line marked by object id 1.
    let n_roads = 1 + rng.below(3);
    let mut roads = Vec::with_capacity(n_roads);
    for r in 0..n_roads {
        let (ux, uy) = if r % 2 == 0 { (gux, guy) } else { (-guy, gux) };
        let (px, py) = (
            rng.range(bounds.x_min, bounds.x_max),
            rng.range(bounds.y_min, bounds.y_max),
        );
        let half = rng.range(3.0, 6.0);
        roads.push((px, py, ux, uy, half));
        for j in 0..ny {
            for i in 0..nx {
                let (dx, dy) = (wx(i) - px, wy(j) - py);
                let across = -dx * uy + dy * ux;
                let along = dx * ux + dy * uy;
                let k = j * nx + i;
                if across.abs() < half && material[k] != Material::Water as u8 {
                    material[k] = Material::Road as u8;
                    let dash = along.rem_euclid(6.0) < 3.0;
                    object[k] = if across.abs() < 0.08 * half.max(1.5) && dash {
                        1
                    } else if across.abs() > half - 0.4 {
                        2 // kerb
                    } else {
                        0
                    };
                }
            }
        }
    }

    // Buildings and plazas on the grid orientation.
    let density = rng.range(0.3, 0.9);
    let area = (bounds.x_max - bounds.x_min) * (bounds.y_max - bounds.y_min);
    let attempts = (density * area / 70.0) as usize + 4;
    for _ in 0..attempts {
        let is_plaza = rng.chance(0.1);
        let long = if is_plaza {
            rng.range(12.0, 35.0)
        } else {
            rng.range(6.0, 26.0)
        };
        let short = long * rng.range(0.35, 0.9);
        let rect = Rect {
            cx: rng.range(bounds.x_min, bounds.x_max),
            cy: rng.range(bounds.y_min, bounds.y_max),
            ux: gux,
            uy: guy,
            half_u: long * 0.5,
            half_v: short * 0.5,
        };
        // Heights: mostly low-rise, some mid-rise, a few towers (3-80 m).
        let pick = rng.unit();
        let eave = if pick < 0.6 {
            rng.range(3.0, 12.0)
        } else if pick < 0.9 {
            rng.range(12.0, 35.0)
        } else {
            rng.range(35.0, 80.0)
        };
        let pitched = !is_plaza && eave < 20.0 && rng.chance(0.55);
        let ridge = if pitched {
            short * rng.range(0.2, 0.45)
        } else {
            0.0
        };
        let id = next_object;
        next_object = next_object.wrapping_add(1).max(1000);
        let placed = place_rect(
            &mut height,
            &mut material,
            &mut object,
            nx,
            ny,
            x0,
            y0,
            cell,
            &rect,
            is_plaza,
            eave,
            ridge,
            id,
        );
        let Some(base) = placed else { continue };
        // Flat roofs carry a few plant rooms / AC units; plazas get parked cars.
        let (units, unit_size, unit_top) = if is_plaza {
            (rng.below(8), (4.4, 1.8), (1.4, 1.6))
        } else if ridge == 0.0 && long > 10.0 {
            (rng.below(4), (1.2, 4.0), (1.0, 3.0))
        } else {
            (0, (0.0, 0.0), (0.0, 0.0))
        };
        for _ in 0..units {
            let (a, b) = (
                rng.range(-rect.half_u + 2.5, rect.half_u - 2.5),
                rng.range(-rect.half_v + 2.0, rect.half_v - 2.0),
            );
            let (l, w) = if is_plaza {
                unit_size
            } else {
                let l = rng.range(unit_size.0, unit_size.1);
                (l, l * rng.range(0.5, 1.0))
            };
            let unit = Rect {
                cx: rect.cx + a * gux - b * guy,
                cy: rect.cy + a * guy + b * gux,
                half_u: l * 0.5,
                half_v: w * 0.5,
                ..rect
            };
            let roof = if is_plaza { 0.0 } else { eave };
            let top = f64::from(base) + roof + rng.range(unit_top.0, unit_top.1);
            let uid = next_object;
            next_object = next_object.wrapping_add(1).max(1000);
            let mat = if is_plaza {
                Material::Car
            } else {
                Material::RoofFlat
            };
            raise_box(
                &mut height,
                &mut material,
                &mut object,
                nx,
                ny,
                x0,
                y0,
                cell,
                &unit,
                top,
                mat,
                uid,
            );
        }
    }

    // Cars in both lanes of every road.
    let reach = (bounds.x_max - bounds.x_min).hypot(bounds.y_max - bounds.y_min);
    for &(px, py, ux, uy, half) in &roads {
        let mut along = -reach;
        while along < reach {
            along += rng.range(6.0, 45.0);
            let side = if rng.chance(0.5) { 0.45 } else { -0.45 } * half;
            let (cx, cy) = (px + along * ux - side * uy, py + along * uy + side * ux);
            let k = node_index(nx, ny, x0, y0, cell, cx, cy);
            if material[k] != Material::Road as u8
                || cx < bounds.x_min
                || cx > bounds.x_max
                || cy < bounds.y_min
                || cy > bounds.y_max
            {
                continue;
            }
            let car = Rect {
                cx,
                cy,
                ux,
                uy,
                half_u: rng.range(2.0, 2.5),
                half_v: 0.9,
            };
            let top = f64::from(height[k]) + rng.range(1.4, 1.7);
            let id = next_object;
            next_object = next_object.wrapping_add(1).max(1000);
            raise_box(
                &mut height,
                &mut material,
                &mut object,
                nx,
                ny,
                x0,
                y0,
                cell,
                &car,
                top,
                Material::Car,
                id,
            );
        }
    }

    // Trees: forest patches, rows along the grid and scattered single trees.
    let forest_seed = rng.next_u64();
    let forest_level = rng.range(0.15, 0.6);
    let n_trees = (area / rng.range(60.0, 200.0)) as usize;
    for _ in 0..n_trees {
        let (tx, ty) = (
            rng.range(bounds.x_min, bounds.x_max),
            rng.range(bounds.y_min, bounds.y_max),
        );
        let in_forest = fbm(forest_seed, tx / 80.0, ty / 80.0, 2) > forest_level;
        if !in_forest && !rng.chance(0.25) {
            continue;
        }
        let k = node_index(nx, ny, x0, y0, cell, tx, ty);
        let m = material[k];
        if m != Material::Grass as u8 && m != Material::Soil as u8 && m != Material::Field as u8 {
            continue;
        }
        let conifer = rng.chance(0.3);
        let radius = if conifer {
            rng.range(1.2, 3.0)
        } else {
            rng.range(2.0, 5.5)
        };
        let tall = if conifer {
            rng.range(8.0, 20.0)
        } else {
            rng.range(4.0, 14.0)
        };
        let id = next_object;
        next_object = next_object.wrapping_add(1).max(1000);
        let lump_seed = rng.next_u64();
        place_tree(
            &mut height,
            &mut material,
            &mut object,
            nx,
            ny,
            x0,
            y0,
            cell,
            tx,
            ty,
            radius,
            tall,
            conifer,
            lump_seed,
            id,
        );
    }

    let sun_elev = rng.range(35.0f64, 65.0).to_radians();
    let sun_az = rng.range(0.0, std::f64::consts::TAU);
    let sun = [
        sun_elev.cos() * sun_az.cos(),
        sun_elev.cos() * sun_az.sin(),
        sun_elev.sin(),
    ];
    let mut scene = Scene {
        x0,
        y0,
        cell,
        nx,
        ny,
        height,
        material,
        object,
        block_max: Vec::new(),
        bx: 0,
        by: 0,
        h_min: 0.0,
        h_max: 0.0,
        sun,
        seed: rng.next_u64(),
    };
    scene.rebuild_acceleration();
    scene
}

fn node_index(nx: usize, ny: usize, x0: f64, y0: f64, cell: f64, x: f64, y: f64) -> usize {
    let i = (((x - x0) / cell).round() as i64).clamp(0, nx as i64 - 1) as usize;
    let j = (((y - y0) / cell).round() as i64).clamp(0, ny as i64 - 1) as usize;
    j * nx + i
}

/// Makes `cells` a flat water surface 0.4 m below their lowest terrain.
fn flood(height: &mut [f32], material: &mut [u8], cells: &[usize]) {
    let level = cells.iter().map(|&k| height[k]).fold(f32::MAX, f32::min) - 0.4;
    for &k in cells {
        height[k] = level;
        material[k] = Material::Water as u8;
    }
}

/// Places a building (or a plaza) if its footprint (with a 1.5 m margin) is free of roads,
/// water and other buildings.
#[allow(clippy::too_many_arguments)]
fn place_rect(
    height: &mut [f32],
    material: &mut [u8],
    object: &mut [u16],
    nx: usize,
    ny: usize,
    x0: f64,
    y0: f64,
    cell: f64,
    rect: &Rect,
    is_plaza: bool,
    eave: f64,
    ridge: f64,
    id: u16,
) -> Option<f32> {
    let margin = 1.5;
    let grown = Rect {
        half_u: rect.half_u + margin,
        half_v: rect.half_v + margin,
        ..*rect
    };
    let (bx0, bx1, by0, by1) = grown.bbox();
    let i0 = (((bx0 - x0) / cell).floor().max(0.0)) as usize;
    let j0 = (((by0 - y0) / cell).floor().max(0.0)) as usize;
    let i1 = ((((bx1 - x0) / cell).ceil()) as usize).min(nx - 1);
    let j1 = ((((by1 - y0) / cell).ceil()) as usize).min(ny - 1);
    if i0 >= i1 || j0 >= j1 {
        return None;
    }
    let mut base = f32::MAX;
    for j in j0..=j1 {
        for i in i0..=i1 {
            let (x, y) = (x0 + i as f64 * cell, y0 + j as f64 * cell);
            let (a, b) = grown.local(x, y);
            if a.abs() <= grown.half_u && b.abs() <= grown.half_v {
                let m = material[j * nx + i];
                let taken = [
                    Material::Road,
                    Material::Water,
                    Material::RoofFlat,
                    Material::RoofPitched,
                    Material::Plaza,
                ]
                .iter()
                .any(|&t| t as u8 == m);
                if taken {
                    return None;
                }
                base = base.min(height[j * nx + i]);
            }
        }
    }
    for j in j0..=j1 {
        for i in i0..=i1 {
            let (x, y) = (x0 + i as f64 * cell, y0 + j as f64 * cell);
            let (a, b) = rect.local(x, y);
            if a.abs() > rect.half_u || b.abs() > rect.half_v {
                continue;
            }
            let k = j * nx + i;
            object[k] = id;
            if is_plaza {
                material[k] = Material::Plaza as u8;
                continue;
            }
            let roof = if ridge > 0.0 {
                material[k] = Material::RoofPitched as u8;
                eave + ridge * (1.0 - b.abs() / rect.half_v)
            } else {
                material[k] = Material::RoofFlat as u8;
                // A parapet 0.5 m wide and 0.8 m high around flat roofs.
                let edge = (rect.half_u - a.abs()).min(rect.half_v - b.abs());
                if edge < 0.5 && eave > 6.0 {
                    eave + 0.8
                } else {
                    eave
                }
            };
            height[k] = base + roof as f32;
        }
    }
    Some(base)
}

/// Raises the nodes inside `rect` to at least `top`, with material `mat` and object `id`.
#[allow(clippy::too_many_arguments)]
fn raise_box(
    height: &mut [f32],
    material: &mut [u8],
    object: &mut [u16],
    nx: usize,
    ny: usize,
    x0: f64,
    y0: f64,
    cell: f64,
    rect: &Rect,
    top: f64,
    mat: Material,
    id: u16,
) {
    let (bx0, bx1, by0, by1) = rect.bbox();
    let i0 = (((bx0 - x0) / cell).floor().max(0.0)) as usize;
    let j0 = (((by0 - y0) / cell).floor().max(0.0)) as usize;
    let i1 = ((((bx1 - x0) / cell).ceil()).max(0.0) as usize).min(nx - 1);
    let j1 = ((((by1 - y0) / cell).ceil()).max(0.0) as usize).min(ny - 1);
    for j in j0..=j1 {
        for i in i0..=i1 {
            let (a, b) = rect.local(x0 + i as f64 * cell, y0 + j as f64 * cell);
            if a.abs() <= rect.half_u && b.abs() <= rect.half_v {
                let k = j * nx + i;
                height[k] = height[k].max(top as f32);
                material[k] = mat as u8;
                object[k] = id;
            }
        }
    }
}

/// Raises a tree crown (round with lumps, or a cone) over the ground around `(tx, ty)`.
#[allow(clippy::too_many_arguments)]
fn place_tree(
    height: &mut [f32],
    material: &mut [u8],
    object: &mut [u16],
    nx: usize,
    ny: usize,
    x0: f64,
    y0: f64,
    cell: f64,
    tx: f64,
    ty: f64,
    radius: f64,
    tall: f64,
    conifer: bool,
    lump_seed: u64,
    id: u16,
) {
    let i0 = (((tx - radius - x0) / cell).floor().max(0.0)) as usize;
    let j0 = (((ty - radius - y0) / cell).floor().max(0.0)) as usize;
    let i1 = ((((tx + radius - x0) / cell).ceil()) as usize).min(nx - 1);
    let j1 = ((((ty + radius - y0) / cell).ceil()) as usize).min(ny - 1);
    let k_centre = node_index(nx, ny, x0, y0, cell, tx, ty);
    let ground = f64::from(height[k_centre]);
    for j in j0..=j1 {
        for i in i0..=i1 {
            let (x, y) = (x0 + i as f64 * cell, y0 + j as f64 * cell);
            let lump = 1.0 + 0.18 * fbm(lump_seed, x / 0.9, y / 0.9, 2);
            let r = ((x - tx).powi(2) + (y - ty).powi(2)).sqrt() / (radius * lump);
            if r >= 1.0 {
                continue;
            }
            let crown = if conifer {
                tall * (1.0 - r)
            } else {
                let trunk = tall * 0.35;
                trunk + (tall - trunk) * (1.0 - r * r).sqrt()
            };
            let k = j * nx + i;
            let h = (ground + crown) as f32;
            if h > height[k] {
                let m = material[k];
                if m == Material::RoofFlat as u8 || m == Material::RoofPitched as u8 {
                    continue;
                }
                height[k] = h;
                material[k] = Material::Tree as u8;
                object[k] = id;
            }
        }
    }
}
