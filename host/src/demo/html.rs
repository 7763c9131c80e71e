//! # A small Markdown → HTML writer for the report
//!
//! The report's Markdown uses a fixed subset, and this writer covers exactly it: ATX
//! headings, paragraphs, `- ` lists, fenced code blocks, pipe tables with an alignment row,
//! and inline `code`, **bold**, images `![alt](src)` and links `[text](href)`. Everything
//! else is text, escaped. Pictures stay relative links, so `report.html` beside its
//! pictures is self-contained without inlining megabytes of PNG. A dependency-free writer
//! because the subset is small and fixed; a full CommonMark crate would be most of the
//! code and none of the need.

/// Escapes `&`, `<`, `>` and `"`.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            _ => out.push(c),
        }
    }
    out
}

/// Inline markup of one line of text.
pub fn inline(s: &str) -> String {
    let mut out = String::new();
    let mut rest = s;
    while !rest.is_empty() {
        if let Some(r) = rest.strip_prefix('`') {
            if let Some(end) = r.find('`') {
                out.push_str(&format!("<code>{}</code>", escape(&r[..end])));
                rest = &r[end + 1..];
                continue;
            }
        }
        if let Some(r) = rest.strip_prefix("**") {
            if let Some(end) = r.find("**") {
                out.push_str(&format!("<strong>{}</strong>", inline(&r[..end])));
                rest = &r[end + 2..];
                continue;
            }
        }
        let image = rest.starts_with("![");
        if image || rest.starts_with('[') {
            let r = &rest[if image { 2 } else { 1 }..];
            if let Some(close) = r.find("](") {
                if let Some(end) = r[close + 2..].find(')') {
                    let text = &r[..close];
                    let href = &r[close + 2..close + 2 + end];
                    if image {
                        out.push_str(&format!(
                            "<img src=\"{}\" alt=\"{}\">",
                            escape(href),
                            escape(text)
                        ));
                    } else {
                        out.push_str(&format!(
                            "<a href=\"{}\">{}</a>",
                            escape(href),
                            inline(text)
                        ));
                    }
                    rest = &r[close + 2 + end + 1..];
                    continue;
                }
            }
        }
        let c = rest.chars().next().unwrap_or(' ');
        out.push_str(&escape(&c.to_string()));
        rest = &rest[c.len_utf8()..];
    }
    out
}

fn cells(line: &str) -> Vec<&str> {
    let t = line.trim();
    let t = t.strip_prefix('|').unwrap_or(t);
    let t = t.strip_suffix('|').unwrap_or(t);
    t.split('|').map(str::trim).collect()
}

fn is_alignment_row(line: &str) -> bool {
    let c = cells(line);
    !c.is_empty()
        && c.iter().all(|s| {
            !s.is_empty() && s.chars().all(|ch| matches!(ch, '-' | ':')) && s.contains('-')
        })
}

const STYLE: &str = "body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;line-height:1.4}\
table{border-collapse:collapse;margin:1em 0}th,td{border:1px solid #bbb;padding:3px 8px}\
th{background:#eee}td.r,th.r{text-align:right}img{max-width:100%;vertical-align:top}\
code{background:#f3f3f3;padding:0 3px}pre{background:#f3f3f3;padding:8px;overflow-x:auto}";

/// The whole page for the Markdown `md`.
pub fn to_html(title: &str, md: &str) -> String {
    let mut out = format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n",
        escape(title)
    );
    let lines: Vec<&str> = md.lines().collect();
    let mut i = 0;
    let mut paragraph: Vec<&str> = Vec::new();
    let flush = |paragraph: &mut Vec<&str>, out: &mut String| {
        if !paragraph.is_empty() {
            let text: Vec<String> = paragraph.iter().map(|l| inline(l.trim())).collect();
            out.push_str(&format!("<p>{}</p>\n", text.join("\n")));
            paragraph.clear();
        }
    };
    while i < lines.len() {
        let line = lines[i];
        let t = line.trim_start();
        if t.is_empty() {
            flush(&mut paragraph, &mut out);
            i += 1;
        } else if t.starts_with("```") {
            flush(&mut paragraph, &mut out);
            out.push_str("<pre><code>");
            i += 1;
            while i < lines.len() && !lines[i].trim_start().starts_with("```") {
                out.push_str(&escape(lines[i]));
                out.push('\n');
                i += 1;
            }
            out.push_str("</code></pre>\n");
            i += 1;
        } else if t.starts_with('#') {
            flush(&mut paragraph, &mut out);
            let level = t.chars().take_while(|&c| c == '#').count().min(6);
            let text = t[level..].trim();
            out.push_str(&format!("<h{level}>{}</h{level}>\n", inline(text)));
            i += 1;
        } else if t.starts_with("- ") {
            flush(&mut paragraph, &mut out);
            out.push_str("<ul>\n");
            while i < lines.len() && lines[i].trim_start().starts_with("- ") {
                out.push_str(&format!(
                    "<li>{}</li>\n",
                    inline(&lines[i].trim_start()[2..])
                ));
                i += 1;
            }
            out.push_str("</ul>\n");
        } else if t.starts_with('|') && i + 1 < lines.len() && is_alignment_row(lines[i + 1]) {
            flush(&mut paragraph, &mut out);
            let right: Vec<bool> = cells(lines[i + 1])
                .iter()
                .map(|s| s.ends_with(':'))
                .collect();
            let class = |k: usize| {
                if right.get(k).copied().unwrap_or(false) {
                    " class=\"r\""
                } else {
                    ""
                }
            };
            out.push_str("<table>\n<tr>");
            for (k, c) in cells(line).iter().enumerate() {
                out.push_str(&format!("<th{}>{}</th>", class(k), inline(c)));
            }
            out.push_str("</tr>\n");
            i += 2;
            while i < lines.len() && lines[i].trim_start().starts_with('|') {
                out.push_str("<tr>");
                for (k, c) in cells(lines[i]).iter().enumerate() {
                    out.push_str(&format!("<td{}>{}</td>", class(k), inline(c)));
                }
                out.push_str("</tr>\n");
                i += 1;
            }
            out.push_str("</table>\n");
        } else {
            paragraph.push(line);
            i += 1;
        }
    }
    flush(&mut paragraph, &mut out);
    out.push_str("</body>\n</html>\n");
    out
}

/// The image sources an HTML page (or Markdown text) links: `src="…"` and `](…)` of images.
pub fn image_links(text: &str) -> Vec<String> {
    let mut links = Vec::new();
    for (marker, end) in [("<img src=\"", '"'), ("![", ')')] {
        let mut rest = text;
        while let Some(pos) = rest.find(marker) {
            rest = &rest[pos + marker.len()..];
            let link = if marker == "![" {
                match rest.find("](") {
                    Some(p) => &rest[p + 2..],
                    None => continue,
                }
            } else {
                rest
            };
            if let Some(e) = link.find(end) {
                links.push(link[..e].to_string());
            }
        }
    }
    links
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_headings_images_and_escaping() {
        let md = "# Title <x>\n\nSome `a<b` and **bold**.\n\n| a | b |\n|---|---:|\n| 1 | 2 & 3 |\n\n![pic](p/a.png)\n\n- one\n- two\n";
        let html = to_html("t", md);
        assert!(html.contains("<h1>Title &lt;x&gt;</h1>"));
        assert!(html.contains("<code>a&lt;b</code>"));
        assert!(html.contains("<strong>bold</strong>"));
        assert!(html.contains("<tr><th>a</th><th class=\"r\">b</th></tr>"));
        assert!(html.contains("<tr><td>1</td><td class=\"r\">2 &amp; 3</td></tr>"));
        assert!(html.contains("<img src=\"p/a.png\" alt=\"pic\">"));
        assert!(html.contains("<li>one</li>\n<li>two</li>"));
        assert_eq!(image_links(&html), vec!["p/a.png".to_string()]);
        assert_eq!(image_links(md), vec!["p/a.png".to_string()]);
    }

    #[test]
    fn fenced_code_is_verbatim() {
        let html = to_html("t", "```\n| not | a table |\n# nor a heading\n```\n");
        assert!(html.contains("<pre><code>| not | a table |\n# nor a heading\n</code></pre>"));
    }
}
