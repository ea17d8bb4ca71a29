//! The printed cells of a tag (from libapriltag's family tables) and of a board, for the
//! renderer and the dataset generator, and which cells along a quad leave its edges clean (for
//! the corner refinement).

use apriltag_sys as sys;

use crate::core::target::TagFamily;
use crate::vision::image::TagBitmap;

/// Why a tag's or a board's cells cannot be had.
#[derive(Debug, thiserror::Error)]
pub enum BitmapError {
    /// A board that cannot be drawn as one bitmap (not a grid of equal tags).
    #[error("{0}")]
    Board(String),
    #[error("tag id {id} is out of range for {family} (0..{count})")]
    IdOutOfRange { family: TagFamily, id: u32, count: u32 },
    /// libapriltag failed (a family or an image it could not create).
    #[error("the AprilTag library: {0}")]
    Library(String),
}

/// Which cells along a tag's quad leave its edges clean (see
/// [`crate::vision::corners::EdgeRefineConfig::inner_dark`]), and the quad's polarity.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct QuadCells {
    /// Light inside a dark ring (tagStandard41h12), not dark on light (tag36h11).
    pub reversed: bool,
    /// Per side s_1 → s_2 → s_3 → s_4 → s_1, bit k for the k-th cell from the side's first
    /// corner: the cell just inside the quad's ring is of the ring's shade and the cell beyond
    /// the ring outside it (if the bitmap has one) of that ring's shade.
    pub clean: [u16; 4],
}

/// The quad the detector finds in `bitmap` (its `width_at_border` cells, centred) and which
/// cells along it are clean. `None` when the quad's ring or the ring outside it is not of one
/// shade all round (then nothing is known about the edges' surroundings).
pub fn quad_cells(bitmap: &TagBitmap) -> Option<QuadCells> {
    let (t, w) = (bitmap.total_width as usize, bitmap.width_at_border as usize);
    if w < 3 || w > t || w > 16 || (t - w) % 2 != 0 {
        return None;
    }
    let o = (t - w) / 2;
    let dark = |row: i64, col: i64| -> Option<bool> {
        ((0..t as i64).contains(&row) && (0..t as i64).contains(&col))
            .then(|| bitmap.cells[row as usize * t + col as usize] < 128)
    };
    let (o, w) = (o as i64, w as i64);
    let ring = |r: i64| -> Vec<Option<bool>> {
        // The square ring r cells out from the quad's own (r = 0), all round.
        let (lo, hi) = (o - r, o + w - 1 + r);
        (lo..=hi).flat_map(|k| [dark(lo, k), dark(hi, k), dark(k, lo), dark(k, hi)]).collect()
    };
    let shade = |r: i64| -> Option<Option<bool>> {
        let cells = ring(r);
        let first = cells[0];
        cells.iter().all(|c| *c == first).then_some(first)
    };
    // The quad's ring is dark (light outside: the margin or the image) or light in a dark ring.
    let reversed = match (shade(0)?, shade(1)) {
        (Some(true), _) => false,
        (Some(false), Some(Some(true))) => true,
        _ => return None,
    };
    let inner = !reversed;
    let outer = reversed;
    // Rows run top to bottom of the printed tag; s_1 is its bottom-right corner. Per side:
    // the cell k along it, one inside the ring, and two outside it (beyond the outer ring).
    let cells = |side: usize, k: i64| -> (Option<bool>, Option<bool>) {
        match side {
            0 => (dark(o + w - 1 - k, o + w - 2), dark(o + w - 1 - k, o + w + 1)), // right, bottom → top
            1 => (dark(o + 1, o + w - 1 - k), dark(o - 2, o + w - 1 - k)),         // top, right → left
            2 => (dark(o + k, o + 1), dark(o + k, o - 2)),                         // left, top → bottom
            _ => (dark(o + w - 2, o + k), dark(o + w + 1, o + k)),                 // bottom, left → right
        }
    };
    let mut clean = [0u16; 4];
    for (side, m) in clean.iter_mut().enumerate() {
        for k in 0..w {
            let (i, b) = cells(side, k);
            if i == Some(inner) && b.is_none_or(|b| b == outer) {
                *m |= 1 << k;
            }
        }
    }
    Some(QuadCells { reversed, clean })
}

/// Per side of the quad s_1 → s_2 → s_3 → s_4 → s_1, which cells along it just inside the
/// black border are dark (bit k: the k-th cell from the side's first corner), for a tag whose
/// quad is a dark ring on light ([`quad_cells`]; `None` otherwise).
pub fn inner_dark_cells(bitmap: &TagBitmap) -> Option<[u16; 4]> {
    quad_cells(bitmap).filter(|q| !q.reversed).map(|q| q.clean)
}

/// A grid-aligned board ([`crate::core::board::Board`]) as one bitmap for the renderer: every tag's
/// border square painted onto white, one white cell around, padded to a square about the
/// board's centre; and the edge (metres) the renderer is to give its border square. Needs
/// axis-aligned tags of one size at whole cells from each other, the board centred on F's
/// origin (as `Board::grid` makes them).
pub fn board_bitmap(board: &crate::core::board::Board) -> Result<(TagBitmap, f64), BitmapError> {
    board_bitmap_text(board).map_err(BitmapError::Board)
}

fn board_bitmap_text(board: &crate::core::board::Board) -> Result<(TagBitmap, f64), String> {
    let family = board.family;
    let w = family.border_cells() as usize;
    let s = board.first_tag_size();
    let cell = s / w as f64;
    let pts = board.plane_points();
    let (xmin, xmax) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.x), b.max(p.x)));
    let (ymin, ymax) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.y), b.max(p.y)));
    let whole = |v: f64| ((v / cell).round() - v / cell).abs() < 1e-6;
    if (xmin + xmax).abs() > 1e-9 || (ymin + ymax).abs() > 1e-9 {
        return Err("the renderer draws boards centred on the target frame's origin".into());
    }
    let (nx, ny) = (((xmax - xmin) / cell).round() as usize, ((ymax - ymin) / cell).round() as usize);
    if nx % 2 != ny % 2 {
        return Err(
            "the board's width and height in cells differ in parity: it cannot be padded to a centred square".into()
        );
    }
    let side = nx.max(ny) + 2;
    let (ox, oy) = ((side - nx) / 2, (side - ny) / 2);
    let mut cells = vec![255u8; side * side];
    for t in &board.tags {
        let c = &t.corners;
        let axis = (c[1][0] - c[0][0]).abs() < 1e-9
            && (c[2][1] - c[1][1]).abs() < 1e-9
            && c[0][1] < c[1][1]
            && c[2][0] < c[1][0];
        let (x0, y1) = (c[2][0], c[2][1]);
        if !axis || ((c[1][1] - c[0][1]) - s).abs() > 1e-9 || !whole(x0 - xmin) || !whole(ymax - y1) {
            return Err(format!(
                "tag {}: the renderer draws axis-aligned tags of one size at whole cells ({cell} m) apart",
                t.id
            ));
        }
        let bm = tag_bitmap(family, t.id).map_err(|e| e.to_string())?;
        let (tw, off) = (bm.total_width as usize, (bm.total_width as usize - w) / 2);
        let (col0, row0) = (ox + ((x0 - xmin) / cell).round() as usize, oy + ((ymax - y1) / cell).round() as usize);
        for r in 0..w {
            for k in 0..w {
                cells[(row0 + r) * side + col0 + k] = bm.cells[(off + r) * tw + off + k];
            }
        }
    }
    Ok((TagBitmap { total_width: side as u32, width_at_border: (side - 2) as u32, cells }, cell * (side - 2) as f64))
}

/// The printed cells of tag `id` of `family` (from the library's `apriltag_to_image`).
pub fn tag_bitmap(family: TagFamily, id: u32) -> Result<TagBitmap, BitmapError> {
    if id >= family.count() {
        return Err(BitmapError::IdOutOfRange { family, id, count: family.count() });
    }
    // SAFETY: the family is created and destroyed here; apriltag_to_image returns a new
    // image_u8 that we copy and destroy.
    unsafe {
        let fam = match family {
            TagFamily::Tag36h11 => sys::tag36h11_create(),
            TagFamily::TagStandard41h12 => sys::tagStandard41h12_create(),
        };
        if fam.is_null() {
            return Err(BitmapError::Library("family create failed".into()));
        }
        let width_at_border = (*fam).width_at_border as u32;
        let im = sys::apriltag_to_image(fam, id as i32);
        let result = if im.is_null() {
            Err(BitmapError::Library("apriltag_to_image failed".into()))
        } else {
            let (w, h, stride) = ((*im).width as usize, (*im).height as usize, (*im).stride as usize);
            let mut cells = Vec::with_capacity(w * h);
            for r in 0..h {
                let row = std::slice::from_raw_parts((*im).buf.add(r * stride), w);
                cells.extend(row.iter().map(|&v| if v > 127 { 255 } else { 0 }));
            }
            sys::image_u8_destroy(im);
            Ok(TagBitmap { total_width: w as u32, width_at_border, cells })
        };
        match family {
            TagFamily::Tag36h11 => sys::tag36h11_destroy(fam),
            TagFamily::TagStandard41h12 => sys::tagStandard41h12_destroy(fam),
        }
        result
    }
}
