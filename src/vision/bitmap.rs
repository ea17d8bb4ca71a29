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

/// A grid-aligned board ([`crate::core::board::Board`]) as one bitmap for the renderer: every tag
/// painted onto white (its border square, and its dark cells outside it: the data bits of the
/// reversed-border families), one white cell around, padded to a square about the board's
/// centre; and the edge (metres) the renderer is to give its border square. Needs axis-aligned
/// tags of one size at whole cells from each other whose printed cells do not overlap, the
/// board centred on F's origin (as `Board::grid` makes them).
pub fn board_bitmap(board: &crate::core::board::Board) -> Result<(TagBitmap, f64), BitmapError> {
    board_bitmap_text(board).map_err(BitmapError::Board)
}

fn board_bitmap_text(board: &crate::core::board::Board) -> Result<(TagBitmap, f64), String> {
    let family = board.family;
    let w = family.border_cells() as usize;
    // Cells a tag's ink reaches beyond its border square, and its white margin beyond that.
    let ink = if family.reversed_border() { (family.total_cells() as usize - w) / 2 } else { 0 };
    let pad = (family.printed_cells() as usize - w) / 2;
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
    let side = nx.max(ny) + 2 * pad;
    let (ox, oy) = ((side - nx) / 2, (side - ny) / 2);
    let mut cells = vec![255u8; side * side];
    // Per tag placed: its id and the top-left cell of its border square.
    let mut placed: Vec<(u32, usize, usize)> = Vec::with_capacity(board.tags.len());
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
        let (col0, row0) = (ox + ((x0 - xmin) / cell).round() as usize, oy + ((ymax - y1) / cell).round() as usize);
        let reach = w + 2 * ink;
        if let Some((other, _, _)) =
            placed.iter().find(|(_, c1, r1)| c1.abs_diff(col0) < reach && r1.abs_diff(row0) < reach)
        {
            return Err(format!(
                "tags {other} and {}: their printed cells overlap ({family} reaches {ink} cells beyond its border \
                 square; leave at least {} cells between tags)",
                t.id,
                2 * ink
            ));
        }
        placed.push((t.id, col0, row0));
        let bm = tag_bitmap(family, t.id).map_err(|e| e.to_string())?;
        let (tw, off) = (bm.total_width as usize, (bm.total_width as usize - w) / 2);
        for r in 0..tw {
            for k in 0..tw {
                let inside = (off..off + w).contains(&r) && (off..off + w).contains(&k);
                let v = bm.cells[r * tw + k];
                if inside || v < 128 {
                    // Within the square: every cell; beyond it the dark ones (the rest is paper).
                    cells[(row0 + r - off) * side + col0 + k - off] = v;
                }
            }
        }
    }
    Ok((TagBitmap { total_width: side as u32, width_at_border: (side - 2) as u32, cells }, cell * (side - 2) as f64))
}

/// One of libapriltag's family structs, created here and destroyed on drop.
struct LibraryFamily {
    ptr: *mut sys::apriltag_family_t,
    destroy: unsafe extern "C" fn(*mut sys::apriltag_family_t),
}

impl LibraryFamily {
    fn new(family: TagFamily) -> Result<Self, BitmapError> {
        type Create = unsafe extern "C" fn() -> *mut sys::apriltag_family_t;
        type Destroy = unsafe extern "C" fn(*mut sys::apriltag_family_t);
        let (create, destroy): (Create, Destroy) = match family {
            TagFamily::Tag16h5 => (sys::tag16h5_create, sys::tag16h5_destroy),
            TagFamily::Tag25h9 => (sys::tag25h9_create, sys::tag25h9_destroy),
            TagFamily::Tag36h11 => (sys::tag36h11_create, sys::tag36h11_destroy),
            TagFamily::TagCircle21h7 => (sys::tagCircle21h7_create, sys::tagCircle21h7_destroy),
            TagFamily::TagCircle49h12 => (sys::tagCircle49h12_create, sys::tagCircle49h12_destroy),
            TagFamily::TagCustom48h12 => (sys::tagCustom48h12_create, sys::tagCustom48h12_destroy),
            TagFamily::TagStandard41h12 => (sys::tagStandard41h12_create, sys::tagStandard41h12_destroy),
            TagFamily::TagStandard52h13 => (sys::tagStandard52h13_create, sys::tagStandard52h13_destroy),
        };
        // SAFETY: the create functions take nothing and return a new family or null.
        let ptr = unsafe { create() };
        if ptr.is_null() {
            return Err(BitmapError::Library(format!("{family}: family create failed")));
        }
        Ok(Self { ptr, destroy })
    }

    fn get(&self) -> &sys::apriltag_family_t {
        // SAFETY: non-null, owned until drop.
        unsafe { &*self.ptr }
    }

    /// The data bits' cells (column, row) in the bitmap, bit_x/bit_y offset by the border's start.
    fn bit_cells(&self) -> Vec<(usize, usize)> {
        let f = self.get();
        let start = ((f.total_width - f.width_at_border) / 2) as u32;
        // SAFETY: bit_x and bit_y hold nbits entries each.
        let (xs, ys) = unsafe {
            (
                std::slice::from_raw_parts(f.bit_x, f.nbits as usize),
                std::slice::from_raw_parts(f.bit_y, f.nbits as usize),
            )
        };
        // Bits outside the border square have negative coordinates, stored as u32 (two's
        // complement): the sum wraps to the cell, as the library's own unsigned arithmetic does.
        xs.iter().zip(ys).map(|(&x, &y)| (x.wrapping_add(start) as usize, y.wrapping_add(start) as usize)).collect()
    }
}

impl Drop for LibraryFamily {
    fn drop(&mut self) {
        // SAFETY: created by the matching create function, destroyed once.
        unsafe { (self.destroy)(self.ptr) }
    }
}

/// What libapriltag's struct of `family` says: (name, ncodes, width_at_border, total_width,
/// reversed_border, nbits), for holding [`TagFamily`]'s stated numbers against the library.
pub fn library_layout(family: TagFamily) -> Result<(String, u32, u32, u32, bool, u32), BitmapError> {
    let lib = LibraryFamily::new(family)?;
    let f = lib.get();
    // SAFETY: the name is a NUL-terminated string owned by the family.
    let name = unsafe { std::ffi::CStr::from_ptr(f.name) }.to_string_lossy().into_owned();
    Ok((name, f.ncodes, f.width_at_border as u32, f.total_width as u32, f.reversed_border, f.nbits))
}

/// The printed cells of tag `id` of `family`: the library's `apriltag_to_image`, except that
/// the cells of a reversed-border family that hold no data bit and belong to neither ring (the
/// circle families' corners, tagCustom48h12's centre; transparent in the published images)
/// are white, as printed on paper; the library leaves them black. The whole bitmap, data bits outside the border square included.
pub fn tag_bitmap(family: TagFamily, id: u32) -> Result<TagBitmap, BitmapError> {
    if id >= family.count() {
        return Err(BitmapError::IdOutOfRange { family, id, count: family.count() });
    }
    let lib = LibraryFamily::new(family)?;
    let f = lib.get();
    let width_at_border = f.width_at_border as u32;
    // SAFETY: apriltag_to_image returns a new image_u8 (or null) that is copied and destroyed.
    let mut bitmap = unsafe {
        let im = sys::apriltag_to_image(lib.ptr, id as i32);
        if im.is_null() {
            return Err(BitmapError::Library("apriltag_to_image failed".into()));
        }
        let (w, h, stride) = ((*im).width as usize, (*im).height as usize, (*im).stride as usize);
        let mut cells = Vec::with_capacity(w * h);
        for r in 0..h {
            let row = std::slice::from_raw_parts((*im).buf.add(r * stride), w);
            cells.extend(row.iter().map(|&v| if v > 127 { 255 } else { 0 }));
        }
        sys::image_u8_destroy(im);
        TagBitmap { total_width: w as u32, width_at_border, cells }
    };
    if f.reversed_border {
        // The white ring is the border square's own; the black ring the one around it. Every
        // other cell that holds no bit is paper.
        let n = bitmap.total_width as usize;
        let white = (n - width_at_border as usize) / 2;
        let depth = |r: usize, c: usize| r.min(c).min(n - 1 - r).min(n - 1 - c);
        let bits = lib.bit_cells();
        for r in 0..n {
            for c in 0..n {
                let d = depth(r, c);
                if d + 1 != white && d != white && !bits.contains(&(c, r)) {
                    bitmap.cells[r * n + c] = 255;
                }
            }
        }
    }
    Ok(bitmap)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_familys_stated_numbers_are_the_librarys() {
        for family in TagFamily::ALL {
            let (name, ncodes, wab, tw, reversed, nbits) = library_layout(family).unwrap();
            assert_eq!(name, family.name());
            assert_eq!(ncodes, family.count(), "{family}: codes");
            assert_eq!(wab as f64, family.border_cells(), "{family}: width_at_border");
            assert_eq!(tw, family.total_cells(), "{family}: total_width");
            assert_eq!(reversed, family.reversed_border(), "{family}: reversed_border");
            assert_eq!(nbits, family.bits(), "{family}: nbits");
        }
    }

    #[test]
    fn every_familys_bitmap_has_its_border_square_and_ring() {
        for family in TagFamily::ALL {
            for id in [0, family.count() - 1] {
                let b = tag_bitmap(family, id).unwrap();
                let (n, w) = (b.total_width as usize, b.width_at_border as usize);
                assert_eq!(n as u32, family.total_cells());
                let q = quad_cells(&b).unwrap_or_else(|| panic!("{family}:{id}: no quad ring"));
                assert_eq!(q.reversed, family.reversed_border(), "{family}:{id}");
                // The outermost ring: white for the classic families (their margin); data bits
                // (dark ones among them) beside white for the others.
                let outer: Vec<u8> = (0..n)
                    .flat_map(|k| [b.cells[k], b.cells[(n - 1) * n + k], b.cells[k * n], b.cells[k * n + n - 1]])
                    .collect();
                assert_eq!(outer.iter().all(|&c| c == 255), !family.reversed_border(), "{family}:{id}");
                assert!(n >= w + 2);
            }
            assert!(matches!(tag_bitmap(family, family.count()), Err(BitmapError::IdOutOfRange { .. })));
        }
        // The circle's corners and the custom family's centre are paper, not ink.
        let c = tag_bitmap(TagFamily::TagCircle21h7, 0).unwrap();
        assert!([0, 1, 7, 8, 9, 17, 63, 71, 72, 80].iter().all(|&i| c.cells[i] == 255));
        let c = tag_bitmap(TagFamily::TagCustom48h12, 0).unwrap();
        assert!([44, 45, 54, 55].iter().all(|&i| c.cells[i] == 255));
        // The library's own cells everywhere for the families without such cells.
        for family in [TagFamily::Tag36h11, TagFamily::TagStandard41h12, TagFamily::TagStandard52h13] {
            let lib = LibraryFamily::new(family).unwrap();
            let b = tag_bitmap(family, 5).unwrap();
            // SAFETY: as in tag_bitmap.
            let raw = unsafe {
                let im = sys::apriltag_to_image(lib.ptr, 5);
                let n = (*im).width as usize;
                let v: Vec<u8> = (0..n * n)
                    .map(|i| if *(*im).buf.add((i / n) * (*im).stride as usize + i % n) > 127 { 255 } else { 0 })
                    .collect();
                sys::image_u8_destroy(im);
                v
            };
            assert_eq!(b.cells, raw, "{family}");
        }
    }
}
