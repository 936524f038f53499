//! JUnit XML reports: one `<testsuite>` per script, one `<testcase>` per step, the form CI
//! servers read. Written by hand: the format needs four elements and attribute escaping, which is
//! less code than adopting an XML crate for it.

use super::run::{ScriptReport, StepStatus};

fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            // XML 1.0 cannot carry most control characters at all.
            c if (c as u32) < 0x20 && !matches!(c, '\t' | '\n' | '\r') => out.push('?'),
            c => out.push(c),
        }
    }
    out
}

/// The JUnit XML document for `reports`.
pub fn render(reports: &[ScriptReport]) -> String {
    let mut out = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<testsuites>\n");
    for r in reports {
        let name = escape(&r.path.display().to_string());
        let count = |s: StepStatus| r.steps.iter().filter(|o| o.status == s).count();
        out.push_str(&format!(
            "  <testsuite name=\"{name}\" tests=\"{}\" failures=\"{}\" errors=\"{}\" skipped=\"{}\" time=\"{:.3}\">\n",
            r.steps.len(),
            count(StepStatus::Failed),
            count(StepStatus::Error),
            count(StepStatus::Skipped),
            r.duration.as_secs_f64()
        ));
        for s in &r.steps {
            out.push_str(&format!(
                "    <testcase classname=\"{name}\" name=\"line {}: {}\" time=\"{:.3}\"",
                s.line,
                escape(&s.text),
                s.duration.as_secs_f64()
            ));
            let msg = escape(&s.message);
            match s.status {
                StepStatus::Passed => out.push_str(&format!(">\n      <system-out>{msg}</system-out>\n    </testcase>\n")),
                StepStatus::Failed => out.push_str(&format!(
                    ">\n      <failure message=\"{msg}\" type=\"expectation\">{msg}</failure>\n    </testcase>\n"
                )),
                StepStatus::Error => out.push_str(&format!(
                    ">\n      <error message=\"{msg}\" type=\"error\">{msg}</error>\n    </testcase>\n"
                )),
                StepStatus::Skipped => out.push_str(&format!(
                    ">\n      <skipped message=\"{msg}\"/>\n    </testcase>\n"
                )),
            }
        }
        out.push_str("  </testsuite>\n");
    }
    out.push_str("</testsuites>\n");
    out
}
