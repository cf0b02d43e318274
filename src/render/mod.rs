//! The project's renderer (feature `render`): the scene drawn with wgpu and the WGSL shaders in
//! `shaders/`. [`draw`] turns a scene frame into a draw list on the CPU; [`gpu`] draws it into a
//! texture the studio shows or the recorder reads back. Works on real GPUs and on Mesa's lavapipe.

pub mod camera;
pub mod draw;
pub mod gpu;
pub mod primitives;

pub use camera::{OrbitCamera, ViewPreset};
pub use draw::{ArrowScale, DrawList, Layers};
pub use gpu::{Gpu, Offscreen, RenderError, RgbaImage, SceneRenderer};

impl RgbaImage {
    /// The image as PNG bytes (fast compression: frames of a recording).
    pub fn to_png(&self) -> Result<Vec<u8>, String> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width, self.height);
            enc.set_color(png::ColorType::Rgba);
            enc.set_depth(png::BitDepth::Eight);
            enc.set_compression(png::Compression::Fast);
            let mut w = enc.write_header().map_err(|e| e.to_string())?;
            w.write_image_data(&self.pixels)
                .map_err(|e| e.to_string())?;
        }
        Ok(out)
    }

    pub fn save_png(&self, path: &std::path::Path) -> Result<(), String> {
        let bytes = self.to_png()?;
        std::fs::write(path, bytes).map_err(|e| format!("{}: cannot write: {e}", path.display()))
    }
}
