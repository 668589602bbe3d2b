//! The paper's published Tables 4–6 (`paper.toml`), rendered in our table layout so a
//! reader sees reproduction and gap side by side.

use super::tables::{Cell, Table};
use serde::Deserialize;

const PAPER: &str = include_str!("paper.toml");

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    table: Vec<Entry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    number: u32,
    suite: String,
    caption: String,
    agents: Vec<String>,
    rows: Vec<Row>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Row {
    task: String,
    cells: Vec<Vec<f64>>,
}

/// Published MT80 baselines drawn as dashed lines in Figure 2: (label, score).
pub const MT80_BASELINES: [(&str, f64); 2] = [("TD-MPC2", 70.6), ("BRC+BC", 64.5)];

fn parse() -> Result<Vec<(String, Table)>, String> {
    let file: File = toml::from_str(PAPER).map_err(|e| format!("paper.toml: {e}"))?;
    file.table
        .into_iter()
        .map(|t| {
            let rows = t
                .rows
                .into_iter()
                .map(|r| {
                    if r.cells.len() != t.agents.len() {
                        return Err(format!(
                            "paper.toml: table {} row {}: cell count",
                            t.number, r.task
                        ));
                    }
                    let cells = r
                        .cells
                        .iter()
                        .map(|c| match c.as_slice() {
                            [m] => Ok(Some(Cell { mean: *m, ci: None })),
                            [m, lo, hi] => Ok(Some(Cell {
                                mean: *m,
                                ci: Some((*lo, *hi)),
                            })),
                            _ => Err(format!(
                                "paper.toml: table {} row {}: a cell is [mean] or [mean, lo, hi]",
                                t.number, r.task
                            )),
                        })
                        .collect::<Result<Vec<_>, _>>()?;
                    Ok((r.task, cells))
                })
                .collect::<Result<Vec<_>, String>>()?;
            Ok((
                t.suite,
                Table {
                    bold_max: true,
                    title: format!("Paper, Table {}. {}", t.number, t.caption),
                    agents: t.agents,
                    rows,
                },
            ))
        })
        .collect()
}

/// Every published table.
pub fn tables() -> Result<Vec<Table>, String> {
    Ok(parse()?.into_iter().map(|(_, t)| t).collect())
}

/// The published table of a suite, if the paper has one.
pub fn table(suite: &str) -> Result<Option<Table>, String> {
    Ok(parse()?
        .into_iter()
        .find(|(s, _)| s == suite)
        .map(|(_, t)| t))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_published_totals_are_as_in_the_paper() {
        let d4rl = table("d4rl").unwrap().unwrap();
        let total = &d4rl.rows.last().unwrap().1;
        assert_eq!(total[2].unwrap().mean, 80.8); // Distributional, the D4RL maximum
        assert_eq!(d4rl.rows.len(), 6);
        let mt80 = table("mt80").unwrap().unwrap();
        assert_eq!(mt80.rows[0].1[1].unwrap().mean, 88.7);
        assert_eq!(tables().unwrap().len(), 3);
        assert!(table("pendulum").unwrap().is_none());
    }
}
