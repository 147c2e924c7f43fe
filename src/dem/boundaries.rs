//! Analytic rigid boundaries: plane walls, the cylindrical container's inner side wall, and the
//! cylindrical intruder (flat bottom disk, side wall, rim edge and top).
//!
//! Sign convention, stated once: every geometry routine returns the unit normal pointing **from
//! the boundary towards the grain centre** and the overlap δ = r − gap (> 0 in contact). Curvature
//! of the boundary is ignored in the contact law (R* = r_grain, the flat-wall limit used by
//! LIGGGHTS, LAMMPS and MercuryDPM); the error is O(r/R_boundary). The rim edge is treated the
//! same way, with the normal from the closest rim point.

use super::vec3::{self, Vec3};

/// Which friction pair a wall uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum WallMaterial {
    /// The container (grain–wall friction).
    Container,
    /// Same friction as the intruder (grain–intruder).
    IntruderLike,
    /// No sliding or rolling friction (the walls of an element test).
    Frictionless,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum WallShape {
    /// Infinite plane through `point` with unit `normal` pointing into the grain region.
    Plane { point: Vec3, normal: Vec3 },
    /// Inner surface of a vertical cylinder (axis parallel to z through `axis_xy`); grains live
    /// inside.
    CylinderInner { axis_xy: [f64; 2], radius: f64 },
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Wall {
    pub shape: WallShape,
    pub material: WallMaterial,
    /// Velocity of the surface \[m/s\]: it enters each contact's relative velocity, and a plane's
    /// point moves with it every step (a cylinder's side only slides). Zero for the fixed walls
    /// of the penetration scene.
    pub velocity: Vec3,
}

/// Contact geometry between a grain and a boundary.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoundaryContact {
    pub normal: Vec3,
    pub overlap: f64,
}

impl Wall {
    pub fn plane(point: Vec3, normal: Vec3, material: WallMaterial) -> Wall {
        let length = vec3::norm(normal);
        Wall {
            shape: WallShape::Plane {
                point,
                normal: vec3::scale(normal, 1.0 / length),
            },
            material,
            velocity: vec3::ZERO,
        }
    }

    /// The penetration scene's container: the floor z = 0 and the inner side of a vertical
    /// cylinder of `radius` about the z axis, both fixed, with the container's friction.
    pub fn cylindrical_container(radius: f64) -> [Wall; 2] {
        [
            Wall::plane([0.0; 3], [0.0, 0.0, 1.0], WallMaterial::Container),
            Wall {
                shape: WallShape::CylinderInner {
                    axis_xy: [0.0, 0.0],
                    radius,
                },
                material: WallMaterial::Container,
                velocity: vec3::ZERO,
            },
        ]
    }

    #[inline]
    pub fn contact(&self, position: Vec3, radius: f64) -> Option<BoundaryContact> {
        match &self.shape {
            WallShape::Plane { point, normal } => {
                let gap = vec3::dot(vec3::sub(position, *point), *normal);
                let overlap = radius - gap;
                (overlap > 0.0).then_some(BoundaryContact {
                    normal: *normal,
                    overlap,
                })
            }
            WallShape::CylinderInner {
                axis_xy,
                radius: wall_radius,
            } => {
                let dx = position[0] - axis_xy[0];
                let dy = position[1] - axis_xy[1];
                let rho2 = dx * dx + dy * dy;
                let reach = wall_radius - radius;
                if rho2 <= reach * reach {
                    return None;
                }
                let rho = rho2.sqrt();
                let overlap = radius + rho - wall_radius;
                if overlap <= 0.0 || rho == 0.0 {
                    return None;
                }
                Some(BoundaryContact {
                    normal: [-dx / rho, -dy / rho, 0.0],
                    overlap,
                })
            }
        }
    }
}

/// Where on the intruder a contact sits; the FDR reports each part separately.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum IntruderPart {
    None = 0,
    Bottom = 1,
    Side = 2,
    Rim = 3,
    Top = 4,
}

/// The flat-bottomed cylindrical intruder, axis along z. `bottom_centre` is the centre of its
/// bottom face, the reference point for the torque it feels.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Intruder {
    pub bottom_centre: Vec3,
    pub radius: f64,
    pub length: f64,
    pub velocity: Vec3,
}

impl Intruder {
    /// Closest-point contact of a sphere with the solid cylinder. A centre inside the solid gives
    /// an overlap larger than the radius, which the kernel's overlap guard turns into an abort.
    #[inline]
    pub fn contact(
        &self,
        position: Vec3,
        grain_radius: f64,
    ) -> Option<(BoundaryContact, IntruderPart)> {
        let c = self.bottom_centre;
        let dz_bottom = position[2] - c[2];
        if dz_bottom < -grain_radius || dz_bottom > self.length + grain_radius {
            return None;
        }
        let dx = position[0] - c[0];
        let dy = position[1] - c[1];
        let rho2 = dx * dx + dy * dy;
        let outer = self.radius + grain_radius;
        if rho2 >= outer * outer {
            return None;
        }
        let rho = rho2.sqrt();
        let radial = if rho > 0.0 {
            [dx / rho, dy / rho, 0.0]
        } else {
            [1.0, 0.0, 0.0]
        };
        let below = dz_bottom < 0.0;
        let above = dz_bottom > self.length;
        let outside_radially = rho > self.radius;
        let (normal, gap, part) = match (below, above, outside_radially) {
            (true, _, false) => ([0.0, 0.0, -1.0], -dz_bottom, IntruderPart::Bottom),
            (_, true, false) => ([0.0, 0.0, 1.0], dz_bottom - self.length, IntruderPart::Top),
            (false, false, true) => (radial, rho - self.radius, IntruderPart::Side),
            (true, _, true) | (_, true, true) => {
                let edge_z = if below { 0.0 } else { self.length };
                let d_rho = rho - self.radius;
                let d_z = dz_bottom - edge_z;
                let distance = (d_rho * d_rho + d_z * d_z).sqrt();
                if distance >= grain_radius || distance == 0.0 {
                    return None;
                }
                let n = [
                    radial[0] * d_rho / distance,
                    radial[1] * d_rho / distance,
                    d_z / distance,
                ];
                let part = if below {
                    IntruderPart::Rim
                } else {
                    IntruderPart::Top
                };
                (n, distance, part)
            }
            (false, false, false) => {
                // Centre inside the solid: leave through the nearest face.
                let to_side = self.radius - rho;
                let to_bottom = dz_bottom;
                let to_top = self.length - dz_bottom;
                if to_bottom <= to_side && to_bottom <= to_top {
                    ([0.0, 0.0, -1.0], -to_bottom, IntruderPart::Bottom)
                } else if to_top <= to_side {
                    ([0.0, 0.0, 1.0], -to_top, IntruderPart::Top)
                } else {
                    (radial, -to_side, IntruderPart::Side)
                }
            }
        };
        let overlap = grain_radius - gap;
        (overlap > 0.0).then_some((BoundaryContact { normal, overlap }, part))
    }
}

/// Force and torque totals on the intruder, per part. Force on the intruder is minus the sum of
/// the forces it exerts on grains; torque is about the centre of its bottom face.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IntruderLoad {
    pub total_force: Vec3,
    pub total_torque: Vec3,
    pub bottom_force: Vec3,
    pub side_force: Vec3,
    pub rim_force: Vec3,
    pub top_force: Vec3,
    pub contacts: u32,
    /// Contacts on the bottom, side, rim and top, in that order.
    pub contacts_per_part: [u32; 4],
}
