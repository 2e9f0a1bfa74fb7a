//! The whole scene as Foxglove draws it: every geom of the model as a primitive
//! (`foxglove.SceneUpdate` on `/scene/entities`, one entity per geom, poses in the
//! world frame) and the planner's mean plan as the object path it predicts.
//!
//! The message types follow Foxglove's JSON schemas (`foxglove.SceneUpdate`,
//! `SceneEntity`, `CubePrimitive`, `SpherePrimitive`, `CylinderPrimitive`,
//! `LinePrimitive`); their JSON schemas for the MCAP file are derived with schemars.

use std::sync::Arc;

use crate::nominal::NominalPlayer;
use pgcem_worker::policy::Prior;
use pgcem_worker::task::plant::{PlantTask, Sim};
use pgcem_worker::task::scene::{geom_poses, geoms, GeomInfo, GeomShape};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Frame the scene poses are expressed in.
pub const WORLD_FRAME: &str = "world";

/// Id of the entity holding the predicted object path.
pub const PLANNED_PATH_ID: &str = "planned_object_path";

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Time {
    pub sec: u64,
    pub nsec: u32,
}

impl Time {
    /// MCAP nanoseconds as a Foxglove time.
    pub fn from_ns(ns: u64) -> Self {
        Time { sec: ns / 1_000_000_000, nsec: (ns % 1_000_000_000) as u32 }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl From<[f64; 3]> for Vector3 {
    fn from(v: [f64; 3]) -> Self {
        Vector3 { x: v[0], y: v[1], z: v[2] }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quaternion {
    pub const IDENTITY: Quaternion = Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 };

    /// From MuJoCo's w-x-y-z order.
    pub fn from_wxyz(q: [f64; 4]) -> Self {
        Quaternion { x: q[1], y: q[2], z: q[3], w: q[0] }
    }

    /// From a row-major rotation matrix (MuJoCo's `xmat`).
    pub fn from_matrix(m: &[f64]) -> Self {
        let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_row_slice(&m[..9]));
        let q = nalgebra::UnitQuaternion::from_rotation_matrix(&r);
        Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }
    }

    fn to_nalgebra(self) -> nalgebra::UnitQuaternion<f64> {
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(self.w, self.x, self.y, self.z))
    }
}

/// One frame of `foxglove.FrameTransforms`.
#[derive(Clone, Debug, PartialEq, Serialize, JsonSchema)]
pub struct FrameTransform {
    pub timestamp: Time,
    pub parent_frame_id: &'static str,
    pub child_frame_id: &'static str,
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `foxglove.FrameTransforms` (`/scene/poses`).
#[derive(Clone, Debug, PartialEq, Serialize, JsonSchema)]
pub struct FrameTransforms {
    pub transforms: [FrameTransform; 3],
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

/// A box; `size` is its full extent along each axis (also for spheres and ellipsoids).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SizedPrimitive {
    pub pose: Pose,
    pub size: Vector3,
    pub color: Color,
}

/// A cylinder along its z axis; `size` is the full extent.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CylinderPrimitive {
    pub pose: Pose,
    pub size: Vector3,
    pub bottom_scale: f64,
    pub top_scale: f64,
    pub color: Color,
}

/// A line strip (`type` 0) through `points`, in the entity's frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LinePrimitive {
    #[serde(rename = "type")]
    pub kind: u8,
    pub pose: Pose,
    pub thickness: f64,
    pub scale_invariant: bool,
    pub points: Vec<Vector3>,
    pub color: Color,
    pub colors: Vec<Color>,
    pub indices: Vec<u32>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct KeyValuePair {
    pub key: String,
    pub value: String,
}

/// One named thing in the 3D panel.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneEntity {
    pub timestamp: Time,
    pub frame_id: String,
    pub id: String,
    /// Zero: until replaced by the entity of the same id.
    pub lifetime: Time,
    pub frame_locked: bool,
    pub metadata: Vec<KeyValuePair>,
    pub cubes: Vec<SizedPrimitive>,
    pub spheres: Vec<SizedPrimitive>,
    pub cylinders: Vec<CylinderPrimitive>,
    pub lines: Vec<LinePrimitive>,
}

/// `foxglove.SceneUpdate`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneUpdate {
    pub deletions: Vec<serde_json::Value>,
    pub entities: Vec<SceneEntity>,
}

/// Builds `/scene/entities` messages for one scene and predicts the object path
/// of a plan on a private copy of the planner's model.
pub struct SceneDrawer<T: PlantTask> {
    geoms: Vec<GeomInfo>,
    /// Plays the plan for the predicted path (the planner's nominal model).
    preview: NominalPlayer<T>,
}

impl<T: PlantTask> SceneDrawer<T> {
    pub fn new(nominal: Arc<T>) -> Self {
        SceneDrawer { geoms: geoms(nominal.model()), preview: NominalPlayer::new(nominal) }
    }

    /// Length of one action of the task drawn.
    pub fn action_dim(&self) -> usize {
        self.preview.action_dim()
    }

    /// Every geom of `sim`'s model at its current pose, plus `path` as a line.
    pub fn scene(&self, sim: &Sim<T>, path: &[[f64; 3]]) -> SceneUpdate {
        let (xpos, xmat) = geom_poses(sim.pm.model(), &sim.data);
        let timestamp = Time::from_ns((sim.time() * 1e9).round().max(0.0) as u64);
        let entity = |id: String| SceneEntity {
            timestamp,
            frame_id: WORLD_FRAME.into(),
            id,
            lifetime: Time { sec: 0, nsec: 0 },
            frame_locked: false,
            metadata: Vec::new(),
            cubes: Vec::new(),
            spheres: Vec::new(),
            cylinders: Vec::new(),
            lines: Vec::new(),
        };
        let mut entities: Vec<SceneEntity> = self
            .geoms
            .iter()
            .enumerate()
            .map(|(i, g)| {
                let mut e = entity(g.name.clone());
                let pose = Pose {
                    position: [xpos[3 * i], xpos[3 * i + 1], xpos[3 * i + 2]].into(),
                    orientation: Quaternion::from_matrix(&xmat[9 * i..9 * i + 9]),
                };
                draw_geom(g, pose, &mut e);
                e
            })
            .collect();
        let mut line = entity(PLANNED_PATH_ID.into());
        line.lines.push(LinePrimitive {
            kind: 0,
            pose: Pose { position: [0.0; 3].into(), orientation: Quaternion::IDENTITY },
            thickness: 0.006,
            scale_invariant: false,
            points: path.iter().map(|&p| p.into()).collect(),
            color: Color { r: 0.1, g: 0.8, b: 0.2, a: 1.0 },
            colors: Vec::new(),
            indices: Vec::new(),
        });
        entities.push(line);
        SceneUpdate { deletions: Vec::new(), entities }
    }

    /// The object positions x_0..x_T that the plan `mean` (`T x action_dim`) leads to
    /// from state `x0` on the planner's model ([`NominalPlayer::play`]): a preview for
    /// the viewer only.
    pub fn planned_object_path(
        &mut self,
        x0: &[f64],
        mean: &[f64],
        residual: bool,
        prior: Option<&dyn Prior>,
    ) -> Vec<[f64; 3]> {
        let mut path = Vec::with_capacity(mean.len() / self.action_dim() + 1);
        path.push(self.preview.start(x0).poses().obj_pos);
        self.preview.play(mean, residual, prior, |_, sim| path.push(sim.poses().obj_pos));
        path
    }
}

fn draw_geom(g: &GeomInfo, pose: Pose, e: &mut SceneEntity) {
    let color = Color { r: g.rgba[0] as f64, g: g.rgba[1] as f64, b: g.rgba[2] as f64, a: g.rgba[3] as f64 };
    let [a, b, c] = g.size;
    let sized = |x: f64, y: f64, z: f64| SizedPrimitive { pose, size: Vector3 { x, y, z }, color };
    e.metadata.push(KeyValuePair { key: "shape".into(), value: format!("{:?}", g.shape) });
    match g.shape {
        GeomShape::Box | GeomShape::Other => e.cubes.push(sized(2.0 * a, 2.0 * b, 2.0 * c)),
        // A plane's size is its half-extent (0 = infinite: drawn 2 m wide) and spacing.
        GeomShape::Plane => {
            let half = |s: f64| if s > 0.0 { s } else { 1.0 };
            e.cubes.push(sized(2.0 * half(a), 2.0 * half(b), 0.001))
        }
        GeomShape::Sphere => e.spheres.push(sized(2.0 * a, 2.0 * a, 2.0 * a)),
        GeomShape::Ellipsoid => e.spheres.push(sized(2.0 * a, 2.0 * b, 2.0 * c)),
        GeomShape::Cylinder => e.cylinders.push(CylinderPrimitive {
            pose,
            size: Vector3 { x: 2.0 * a, y: 2.0 * a, z: 2.0 * b },
            bottom_scale: 1.0,
            top_scale: 1.0,
            color,
        }),
        // A capsule: its cylinder plus a sphere at each end of its z axis.
        GeomShape::Capsule => {
            e.cylinders.push(CylinderPrimitive {
                pose,
                size: Vector3 { x: 2.0 * a, y: 2.0 * a, z: 2.0 * b },
                bottom_scale: 1.0,
                top_scale: 1.0,
                color,
            });
            let axis = rotate(pose.orientation, [0.0, 0.0, b]);
            for sign in [-1.0, 1.0] {
                let p = pose.position;
                let end = Pose {
                    position: Vector3 {
                        x: p.x + sign * axis[0],
                        y: p.y + sign * axis[1],
                        z: p.z + sign * axis[2],
                    },
                    orientation: pose.orientation,
                };
                e.spheres.push(SizedPrimitive {
                    pose: end,
                    size: Vector3 { x: 2.0 * a, y: 2.0 * a, z: 2.0 * a },
                    color,
                });
            }
        }
    }
}

/// `v` rotated by the unit quaternion `q`.
fn rotate(q: Quaternion, v: [f64; 3]) -> [f64; 3] {
    let r = q.to_nalgebra() * nalgebra::Vector3::new(v[0], v[1], v[2]);
    [r.x, r.y, r.z]
}
