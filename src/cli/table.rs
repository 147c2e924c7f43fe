//! Rendering query results as an aligned table, CSV or JSON.

use super::Format;
use crate::db::Cell;
use crate::db::QueryResult;

fn cell(v: &Cell) -> String {
    v.to_text()
}

/// CSV by the `csv` crate (RFC 4180 quoting of commas, quotes, `\n` and `\r`), `\n` line ends.
fn render_csv(result: &QueryResult) -> String {
    let mut writer = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    let row_error = "writing CSV to memory cannot fail";
    writer.write_record(&result.columns).expect(row_error);
    for row in &result.rows {
        writer.write_record(row.iter().map(cell)).expect(row_error);
    }
    String::from_utf8(writer.into_inner().expect(row_error)).expect("CSV of UTF-8 text")
}

pub(super) fn render(result: &QueryResult, format: Format) -> String {
    let mut out = String::new();
    match format {
        Format::Csv => out.push_str(&render_csv(result)),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_quotes_separators_quotes_and_both_line_ends() {
        let result = QueryResult {
            columns: vec!["a".into(), "b,c".into()],
            rows: vec![vec![Cell::Text("x\r\ny \"q\"".into()), Cell::Real(0.1)]],
        };
        assert_eq!(render_csv(&result), "a,\"b,c\"\n\"x\r\ny \"\"q\"\"\",0.1\n");
    }
}
