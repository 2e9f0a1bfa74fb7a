//! What a viewer needs to draw the whole scene: every geom's shape and colour
//! (fixed by the model) and its world pose (read from `mjData` after a step).

use crate::mujoco::{engine, Data, Model, ObjType};

/// The primitive a geom is drawn as.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GeomShape {
    /// An infinite plane, drawn as a thin square of its visual half-size.
    Plane,
    Sphere,
    /// A cylinder with hemispherical caps (radius, half-length along z).
    Capsule,
    Ellipsoid,
    Cylinder,
    Box,
    /// A mesh or height field: drawn as its bounding box.
    Other,
}

/// One geom as the model defines it.
#[derive(Clone, Debug, PartialEq)]
pub struct GeomInfo {
    /// The geom's name, or `geom<i>` for an unnamed one.
    pub name: String,
    pub shape: GeomShape,
    /// MuJoCo's `geom_size` (half-sizes; radius and half-length for capsules and cylinders).
    pub size: [f64; 3],
    /// Colour: the material's if the geom has one, else `geom_rgba`.
    pub rgba: [f32; 4],
}

/// Every geom of `model`, in id order.
pub fn geoms(model: &Model) -> Vec<GeomInfo> {
    let m = model.raw();
    let n = model.ngeom();
    // SAFETY: `m` is the live model of `model`; MuJoCo points each array into its buffer
    // (non-null, even when empty) with ngeom entries times its width, alive while `model` is.
    let (kind, size, rgba, matid) = unsafe {
        (
            std::slice::from_raw_parts(m.geom_type, n),
            std::slice::from_raw_parts(m.geom_size, 3 * n),
            std::slice::from_raw_parts(m.geom_rgba, 4 * n),
            std::slice::from_raw_parts(m.geom_matid, n),
        )
    };
    // SAFETY: as above: mat_rgba holds 4 floats per material of the live model.
    let mat_rgba = unsafe { std::slice::from_raw_parts(m.mat_rgba, 4 * m.nmat as usize) };
    (0..n)
        .map(|i| {
            let name = model.name(ObjType::Geom, i);
            let colour = match usize::try_from(matid[i]) {
                Ok(mat) if mat < m.nmat as usize => &mat_rgba[4 * mat..4 * mat + 4],
                _ => &rgba[4 * i..4 * i + 4],
            };
            GeomInfo {
                name: if name.is_empty() { format!("geom{i}") } else { name },
                shape: shape_of(kind[i]),
                size: [size[3 * i], size[3 * i + 1], size[3 * i + 2]],
                rgba: [colour[0], colour[1], colour[2], colour[3]],
            }
        })
        .collect()
}

fn shape_of(kind: std::os::raw::c_int) -> GeomShape {
    const SHAPES: [GeomShape; 6] = [
        GeomShape::Plane,
        GeomShape::Sphere,
        GeomShape::Capsule,
        GeomShape::Ellipsoid,
        GeomShape::Cylinder,
        GeomShape::Box,
    ];
    engine::GEOM_TYPES.iter().position(|&t| t == kind).map_or(GeomShape::Other, |i| SHAPES[i])
}

/// World positions (`3 x ngeom`) and rotation matrices (`9 x ngeom`, row-major) of
/// every geom, as of the last forward pass or step of `data`. Panics unless `data`
/// was made for a model of `model`'s sizes.
pub fn geom_poses<'a>(model: &Model, data: &'a Data) -> (&'a [f64], &'a [f64]) {
    assert!(data.fits(model), "geom_poses: the data was made for a model of other sizes");
    let n = model.ngeom();
    let d = data.raw();
    // SAFETY: `data` has `model`'s sizes (asserted), so both arrays hold ngeom entries (times
    // their width), alive and unchanged while `data` is borrowed.
    unsafe {
        (std::slice::from_raw_parts(d.geom_xpos, 3 * n), std::slice::from_raw_parts(d.geom_xmat, 9 * n))
    }
}
