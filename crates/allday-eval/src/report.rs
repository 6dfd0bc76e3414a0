//! A Markdown table of results in the paper's column order.

use crate::metrics::DepthErrors;

/// The column headers, in the paper's order (lower is better for the first four).
pub const COLUMNS: [&str; 7] = ["Abs Rel", "Sq Rel", "RMSE", "RMSE log", "δ < 1.25", "δ < 1.25²", "δ < 1.25³"];

/// A Markdown table with one row per `(name, errors)`, three decimals, as the paper's.
pub fn markdown_table(rows: &[(&str, DepthErrors)]) -> String {
    let mut s = format!("| Method | {} |\n|---|{}\n", COLUMNS.join(" | "), "---:|".repeat(COLUMNS.len()));
    for (name, e) in rows {
        let cells: Vec<String> = e.to_array().iter().map(|v| format!("{v:.3}")).collect();
        s.push_str(&format!("| {} | {} |\n", name.replace('|', "\\|"), cells.join(" | ")));
    }
    s
}
