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

/// One CSV record (RFC 4180 quoting by the `csv` crate), `\n`-terminated.
fn csv_record(fields: impl Iterator<Item = String>) -> Vec<u8> {
    let mut writer = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    let error = "writing CSV to memory cannot fail";
    writer.write_record(fields).expect(error);
    writer.into_inner().expect(error)
}

fn json_row(columns: &[String], row: &[Cell]) -> serde_json::Value {
    let mut object = serde_json::Map::new();
    for (c, v) in columns.iter().zip(row) {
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
}

/// Runs a user query and writes its answer as it streams: CSV and JSON row by row (bounded
/// memory whatever the row count), the aligned table from its first `limit` rows (widths need
/// them all), then how many more there were. Write errors (a closed pipe) stop the query.
pub(super) fn stream_query(
    db: &crate::db::Db,
    sql: &str,
    timeout: std::time::Duration,
    format: Format,
    limit: usize,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<Result<(), String>> {
    struct Sink<'a> {
        out: &'a mut dyn std::io::Write,
        columns: Vec<String>,
        kept: Vec<Vec<Cell>>,
        beyond: u64,
        rows: u64,
        write_error: Option<std::io::Error>,
    }
    let sink = std::cell::RefCell::new(Sink {
        out,
        columns: Vec::new(),
        kept: Vec::new(),
        beyond: 0,
        rows: 0,
        write_error: None,
    });
    let answer = db.query_streaming(
        sql,
        timeout,
        &mut |c: &[String]| {
            let mut s = sink.borrow_mut();
            s.columns = c.to_vec();
            let header = match format {
                Format::Csv => csv_record(c.iter().cloned()),
                Format::Json => b"[".to_vec(),
                Format::Table => Vec::new(),
            };
            if let Err(e) = s.out.write_all(&header) {
                s.write_error = Some(e);
            }
        },
        &mut |row: Vec<Cell>| -> bool {
            let mut s = sink.borrow_mut();
            let s = &mut *s;
            let result = match format {
                Format::Csv => s.out.write_all(&csv_record(row.iter().map(cell))),
                Format::Json => {
                    let separator: &[u8] = if s.rows == 0 { b"\n" } else { b",\n" };
                    let text = json_row(&s.columns, &row).to_string();
                    s.out
                        .write_all(separator)
                        .and_then(|_| s.out.write_all(text.as_bytes()))
                }
                Format::Table => {
                    if s.kept.len() < limit {
                        s.kept.push(row);
                    } else {
                        s.beyond += 1;
                    }
                    Ok(())
                }
            };
            s.rows += 1;
            match result {
                Ok(()) => true,
                Err(e) => {
                    s.write_error = Some(e);
                    false
                }
            }
        },
    );
    let sink = sink.into_inner();
    if let Err(e) = answer {
        return Ok(Err(e.to_string()));
    }
    if let Some(e) = sink.write_error {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            return Ok(Ok(()));
        }
        return Err(e.into());
    }
    let out = sink.out;
    match format {
        Format::Csv => {}
        Format::Json => out.write_all(if sink.rows == 0 { b"]\n" } else { b"\n]\n" })?,
        Format::Table => {
            let shown = QueryResult {
                columns: sink.columns,
                rows: sink.kept,
            };
            out.write_all(render(&shown, Format::Table).as_bytes())?;
            if sink.beyond > 0 {
                writeln!(
                    out,
                    "({} more rows not shown: --limit N, or --format csv for all of them)",
                    sink.beyond
                )?;
            }
        }
    }
    Ok(Ok(()))
}

pub(super) fn render(result: &QueryResult, format: Format) -> String {
    let mut out = String::new();
    match format {
        Format::Csv => out.push_str(&render_csv(result)),
        Format::Json => {
            let rows: Vec<serde_json::Value> = result
                .rows
                .iter()
                .map(|row| json_row(&result.columns, row))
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

/// Writes `rows` as a CSV file whose header is the row type's field names (serde), so a column
/// and its value are named in one place; quoting by the `csv` crate, `\n` line ends.
pub(super) fn write_csv_rows<T: serde::Serialize>(
    path: &std::path::Path,
    rows: impl IntoIterator<Item = T>,
) -> anyhow::Result<()> {
    let mut writer = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_path(path)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    for row in rows {
        writer
            .serialize(row)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    }
    writer
        .flush()
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(())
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
