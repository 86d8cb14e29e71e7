pub mod camera;
pub mod physics;
