//! A plain 8-bit gray image: the currency between sources, the renderer, the detector and
//! the viewer. Row-major, `width × height` bytes, no padding.

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GrayImage {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<u8>,
}

impl GrayImage {
    pub fn new(width: u32, height: u32, fill: u8) -> Self {
        Self { width, height, pixels: vec![fill; width as usize * height as usize] }
    }

    pub fn get(&self, col: u32, row: u32) -> u8 {
        self.pixels[row as usize * self.width as usize + col as usize]
    }

    /// The `width × height` window whose top-left pixel is (col, row), clipped to the image.
    pub fn crop(&self, col: u32, row: u32, width: u32, height: u32) -> Self {
        let w = width.min(self.width.saturating_sub(col));
        let h = height.min(self.height.saturating_sub(row));
        let mut pixels = Vec::with_capacity(w as usize * h as usize);
        for r in row..row + h {
            let start = r as usize * self.width as usize + col as usize;
            pixels.extend_from_slice(&self.pixels[start..start + w as usize]);
        }
        Self { width: w, height: h, pixels }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crop_takes_the_window_and_clips_at_the_border() {
        let img = GrayImage { width: 4, height: 3, pixels: (0..12).collect() };
        let c = img.crop(1, 1, 2, 2);
        assert_eq!((c.width, c.height, c.pixels.clone()), (2, 2, vec![5, 6, 9, 10]));
        let c = img.crop(3, 2, 5, 5);
        assert_eq!((c.width, c.height, c.pixels), (1, 1, vec![11]));
    }
}

/// A tag's cells as printed: `total_width²` values (0 black, 255 white), row-major, row 0 at
/// the top. The black border is the square of `width_at_border` cells in the middle.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TagBitmap {
    pub total_width: u32,
    pub width_at_border: u32,
    pub cells: Vec<u8>,
}
