//! Camera and occlusion geometry (MODEL.md §4, paper III-D): frusta, body polygons, shadows and the
//! signed distance that decides measurement availability.

pub mod camera;
pub mod feature;
pub mod polygon;
pub mod screening;
pub mod separation;
pub mod visibility;

pub use camera::{Frustum, footprint_log_ratio};
pub use feature::{Feature, FeatureKind, NO_OCCLUDER, SdGradient};
pub use polygon::ConvexPolygon;
pub use separation::{SeparationQuery, SeparationShape};
pub use visibility::{
    MAX_COORDINATE, OcclusionMode, Query, SdPath, SignedDistance, Visibility, signed_distance_for_availability,
    smooth_availability, smooth_availability_derivative,
};
