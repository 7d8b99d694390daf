//! `/swarm/scene`: a `foxglove.SceneUpdate` that Foxglove's 3D panel draws as it comes, in frame
//! `world` (the plane z = 0): a sphere and its index per UAV, and the target with the circle of
//! radius r_d the swarm is to fly.

use encircle_runtime::msg::{flags, SwarmState, UavState};
use foxglove::schemas::{
    line_primitive, Color, CubePrimitive, LinePrimitive, Point3, Pose, Quaternion, SceneEntity,
    SceneUpdate, SpherePrimitive, TextPrimitive, Timestamp, Vector3,
};

pub(super) const SCENE_TOPIC: &str = "/swarm/scene";
const FRAME: &str = "world";
/// Points of the drawn circle.
const CIRCLE_POINTS: usize = 72;

/// What each update of the scene shares: the sizes, and the circle about the origin.
pub(super) struct Scene {
    /// A UAV's sphere, m: a tenth of r_d, so that the swarm reads at any scale.
    size: f64,
    circle: Vec<Point3>,
}

fn at(x: f64, y: f64, z: f64) -> Option<Pose> {
    Some(Pose {
        position: Some(Vector3 { x, y, z }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }),
    })
}

fn rgb(r: f64, g: f64, b: f64) -> Option<Color> {
    Some(Color { r, g, b, a: 1.0 })
}

fn cube(size: f64) -> Option<Vector3> {
    Some(Vector3 {
        x: size,
        y: size,
        z: size,
    })
}

/// A UAV's colour: what the plant's flags say of it.
fn colour(u: &UavState) -> Option<Color> {
    if u.flags & flags::REMOVED != 0 {
        rgb(0.5, 0.5, 0.5)
    } else if u.flags & (flags::FAILSAFE | flags::INVALID_STATE) != 0 {
        rgb(0.9, 0.1, 0.1)
    } else if u.flags & flags::NEAR_MISS != 0 {
        rgb(1.0, 0.6, 0.0)
    } else {
        rgb(0.1, 0.5, 1.0)
    }
}

impl Scene {
    pub(super) fn new(r_d: f64) -> Self {
        let circle = (0..CIRCLE_POINTS)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / CIRCLE_POINTS as f64;
                Point3 {
                    x: r_d * a.cos(),
                    y: r_d * a.sin(),
                    z: 0.0,
                }
            })
            .collect();
        Self {
            size: (r_d / 10.0).max(1e-3),
            circle,
        }
    }

    fn entity(&self, s: &SwarmState, id: String) -> SceneEntity {
        SceneEntity {
            timestamp: Some(Timestamp::new(
                (s.t_ns / 1_000_000_000) as u32,
                (s.t_ns % 1_000_000_000) as u32,
            )),
            frame_id: FRAME.into(),
            id,
            ..Default::default()
        }
    }

    /// The scene at sample `s`: every UAV whose position is finite (one that is not keeps its
    /// last sphere), and the target if its position is.
    pub(super) fn update(&self, s: &SwarmState) -> SceneUpdate {
        let mut entities = Vec::with_capacity(s.active().len() + 1);
        for (i, u) in s.active().iter().enumerate() {
            if !(u.x.is_finite() && u.y.is_finite()) {
                continue;
            }
            let mut e = self.entity(s, format!("uav/{i}"));
            e.spheres.push(SpherePrimitive {
                pose: at(u.x, u.y, 0.0),
                size: cube(self.size),
                color: colour(u),
            });
            e.texts.push(TextPrimitive {
                pose: at(u.x, u.y, self.size),
                billboard: true,
                font_size: 14.0,
                scale_invariant: true,
                color: rgb(1.0, 1.0, 1.0),
                text: i.to_string(),
            });
            entities.push(e);
        }
        let tg = s.target;
        if tg.x.is_finite() && tg.y.is_finite() {
            let mut e = self.entity(s, "target".into());
            e.cubes.push(CubePrimitive {
                pose: at(tg.x, tg.y, 0.0),
                size: cube(self.size),
                color: rgb(0.1, 0.8, 0.2),
            });
            e.lines.push(LinePrimitive {
                r#type: line_primitive::Type::LineLoop as i32,
                pose: at(tg.x, tg.y, 0.0),
                thickness: 1.5,
                scale_invariant: true,
                points: self.circle.clone(),
                color: rgb(0.1, 0.8, 0.2),
                ..Default::default()
            });
            entities.push(e);
        }
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }
}
