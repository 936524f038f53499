//! The printable target: an SVG of the checkerboard at its true size in millimetres (the
//! `width`/`height` carry the unit, the `viewBox` is in mm), with a margin of paper around it and
//! a caption naming the board, so a print at 100 % scale is the target the fit assumes.

use super::Checkerboard;

/// Paper around the squares in the printed file, mm.
pub const PRINT_MARGIN_MM: f64 = 10.0;

/// The SVG text of `board`.
pub fn svg(board: &Checkerboard) -> String {
    let q = board.square_mm;
    let (bw, bh) = (board.squares_x as f64 * q, board.squares_y as f64 * q);
    let m = PRINT_MARGIN_MM;
    let (w, h) = (bw + 2.0 * m, bh + 2.0 * m + 6.0);
    let mut s = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n\
         <svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}mm\" height=\"{h}mm\" viewBox=\"0 0 {w} {h}\">\n\
         <title>brushcam lens calibration target: checkerboard {board}</title>\n\
         <rect x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\" fill=\"#ffffff\"/>\n\
         <g fill=\"#000000\" shape-rendering=\"crispEdges\">\n"
    );
    for j in 0..board.squares_y {
        for i in 0..board.squares_x {
            // The top-left square is black, as the simulator prints it.
            if (i + j) % 2 == 0 {
                s.push_str(&format!(
                    "<rect x=\"{}\" y=\"{}\" width=\"{q}\" height=\"{q}\"/>\n",
                    m + i as f64 * q,
                    m + j as f64 * q
                ));
            }
        }
    }
    s.push_str("</g>\n");
    s.push_str(&format!(
        "<text x=\"{m}\" y=\"{}\" font-family=\"sans-serif\" font-size=\"3\">brushcam calibrate lens: {board}; print at 100 % (no fit to page)</text>\n</svg>\n",
        m + bh + 5.0
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_svg_has_the_boards_size_in_mm_and_every_black_square() {
        let b = Checkerboard::DEFAULT;
        let text = svg(&b);
        assert!(text.contains("width=\"56mm\""), "{text}");
        // 9 x 7 = 63 squares, 32 of them black (the corner squares are).
        let black = text.matches("<rect x=").count() - 1;
        assert_eq!(black, 32);
    }
}
