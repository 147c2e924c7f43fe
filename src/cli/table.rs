//! Rendering query results as an aligned table, CSV or JSON.

use super::Format;
use crate::db::Cell;
use crate::db::QueryResult;

fn cell(v: &Cell) -> String {
    v.to_text()
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

pub(super) fn render(result: &QueryResult, format: Format) -> String {
    let mut out = String::new();
    match format {
        Format::Csv => {
            out.push_str(
                &result
                    .columns
                    .iter()
                    .map(|c| csv_field(c))
                    .collect::<Vec<_>>()
                    .join(","),
            );
            out.push('\n');
            for row in &result.rows {
                out.push_str(
                    &row.iter()
                        .map(|v| csv_field(&cell(v)))
                        .collect::<Vec<_>>()
                        .join(","),
                );
                out.push('\n');
            }
        }
        Format::Json => {
            let rows: Vec<serde_json::Value> = result
                .rows
                .iter()
                .map(|row| {
                    let mut object = serde_json::Map::new();
                    for (c, v) in result.columns.iter().zip(row) {
                        let j = match v {
                            Cell::Null => serde_json::Value::Null,
                            Cell::Integer(i) => serde_json::json!(i),
                            Cell::Real(x) => serde_json::json!(x),
                            Cell::Text(s) => serde_json::json!(s),
                            Cell::Blob(b) => serde_json::json!(format!("<{} bytes>", b.len())),
                        };
                        object.insert(c.clone(), j);
                    }
                    serde_json::Value::Object(object)
                })
                .collect();
            out.push_str(&serde_json::to_string_pretty(&rows).unwrap());
            out.push('\n');
        }
        Format::Table => {
            let cells: Vec<Vec<String>> = result
                .rows
                .iter()
                .map(|r| r.iter().map(cell).collect())
                .collect();
            let mut widths: Vec<usize> = result.columns.iter().map(|c| c.chars().count()).collect();
            for row in &cells {
                for (i, c) in row.iter().enumerate() {
                    widths[i] = widths[i].max(c.chars().count()).min(60);
                }
            }
            let line = |values: &[String]| {
                values
                    .iter()
                    .enumerate()
                    .map(|(i, v)| {
                        let v: String = v.chars().take(60).collect();
                        format!("{v:<width$}", width = widths[i])
                    })
                    .collect::<Vec<_>>()
                    .join("  ")
                    .trim_end()
                    .to_string()
            };
            out.push_str(&line(&result.columns));
            out.push('\n');
            out.push_str(
                &widths
                    .iter()
                    .map(|w| "-".repeat(*w))
                    .collect::<Vec<_>>()
                    .join("  "),
            );
            out.push('\n');
            for row in &cells {
                out.push_str(&line(row));
                out.push('\n');
            }
            out.push_str(&format!(
                "({} row{})\n",
                cells.len(),
                if cells.len() == 1 { "" } else { "s" }
            ));
        }
    }
    out
}
