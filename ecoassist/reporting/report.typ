// The validation report's PDF: how each kind of block that ecoassist/reporting/pdf.py lists looks.
// Every text arrives as a JSON string and is placed as text, never read as markup, so that FMU names,
// paths and error messages print as they are.

#let data = json("report.json")
#let accent = rgb("#1f4e79")
#let ink = rgb("#1f2933")
#let muted = rgb("#5f6b7a")
#let rule = rgb("#d9dee5")
#let head-bg = rgb("#f3f5f8")
#let stripe = rgb("#fafbfc")
#let error-ink = rgb("#8a4b00")
#let mono = "DejaVu Sans Mono"

#set document(title: data.title, author: "EcoAssist", keywords: ("validation report", data.run_name))
#set text(font: "DejaVu Sans", size: 8.5pt, fill: ink, lang: "en", hyphenate: false)
#set par(leading: 0.55em, spacing: 0.9em)
#show link: set text(fill: accent)

#show heading.where(level: 1): it => block(above: 1.4em, below: 0.8em, sticky: true, width: 100%, {
  set text(size: 14pt, weight: "bold", fill: accent)
  if it.numbering != none { counter(heading).display(it.numbering) + h(0.6em) }
  it.body
  v(-0.55em)
  line(length: 100%, stroke: 1.2pt + accent)
})
#show heading.where(level: 2): it => block(above: 1.2em, below: 0.6em, sticky: true, {
  set text(size: 10.5pt, weight: "bold")
  if it.numbering != none { counter(heading).display(it.numbering) + h(0.5em) }
  it.body
})

// the section a page belongs to: the first that starts on it, else the last that started before it
#let current-section() = {
  let here-page = here().page()
  let starting = query(heading.where(level: 1)).filter(h => h.location().page() == here-page)
  let before = query(heading.where(level: 1).before(here()))
  if starting.len() > 0 { starting.first().body } else if before.len() > 0 { before.last().body }
}

#set page(
  paper: "a4",
  flipped: true,
  margin: (x: 14mm, top: 17mm, bottom: 14mm),
  header: context {
    set text(size: 7pt, fill: muted)
    grid(columns: (1fr, auto), column-gutter: 2em, data.title, current-section())
    v(-0.5em)
    line(length: 100%, stroke: 0.4pt + rule)
  },
  footer: context {
    set text(size: 7pt, fill: muted)
    grid(columns: (1fr, auto), [EcoAssist #data.version · generated #data.generated],
         [page #counter(page).display() of #counter(page).final().first()])
  },
)

#let status-badge(s) = {
  let colors = data.status_colors.at(s, default: none)
  if colors == none { s } else {
    box(fill: rgb(colors.at(1)), inset: (x: 4pt, y: 1.5pt), outset: (y: 1pt), radius: 5pt,
        text(fill: rgb(colors.at(0)), weight: "bold", s))
  }
}

#let caption(s) = block(above: 0.5em, below: 1em, text(size: 7.5pt, fill: muted, s))

#let missing(s) = block(width: 100%, inset: (x: 10pt, y: 8pt), radius: 4pt, fill: rgb("#f6f7f9"),
                        stroke: (paint: rgb("#9ca3af"), thickness: 0.6pt, dash: "dashed"), above: 0.6em,
                        below: 1em, text(size: 9pt, fill: rgb("#4b5563"), s))

#let report-table(b) = {
  let n = b.columns.len()
  let aligns = b.align.map(a => if a == "right" { right } else { left })
  let cells = ()
  for row in b.rows {
    for (j, cell) in row.enumerate() {
      let span = if j == row.len() - 1 and row.len() < n { n - j } else { 1 }
      let body = if span > 1 { text(font: mono, fill: error-ink, cell) }
        else if j == b.status_col { status-badge(cell) }
        else if j in b.mono { text(font: mono, size: 0.95em, cell) }
        else if b.kv and j == 0 { strong(cell) }
        else { cell }
      cells.push(table.cell(colspan: span, align: if span == 1 { aligns.at(j) } else { left }, body))
    }
  }
  let header = if b.kv { () } else {
    (table.header(..b.columns.enumerate().map(((j, c)) => table.cell(align: aligns.at(j), strong(c)))),)
  }
  // a short table moves to the next page whole; a long one starts only where its header and a few rows
  // fit (an empty unbreakable block of that height goes first, then is taken back), so that neither
  // leaves a header, or the heading stuck to it, alone at a page's bottom
  let short = b.rows.len() <= 12
  if not short {
    block(breakable: false, width: 100%, height: 9em, above: 0.6em, below: 0pt, [])
    v(-9em)
  }
  block(width: 100%, breakable: not short, above: if short { 0.6em } else { 0pt },
        below: if b.caption == "" { 1.2em } else { 0.4em }, {
    set text(size: b.size * 1pt)
    set par(leading: 0.4em)
    table(
      columns: b.widths.map(w => w * 1fr),
      inset: (x: 3.5pt, y: 3pt),
      stroke: (x, y) => (bottom: 0.5pt + rule, top: if y == 0 { 0.5pt + rule }),
      fill: (x, y) => if b.kv { if x == 0 { head-bg } } else if y == 0 { head-bg } else if calc.even(y) { stripe },
      ..header,
      ..cells,
    )
  })
  if b.caption != "" { caption(b.caption) }
}

#let report-figure(b) = block(breakable: false, width: 100%, above: 0.6em, below: 0.8em, {
  if b.height_cm == none { image(b.file, width: 100%) }
  else { align(center, image(b.file, height: b.height_cm * 1cm, width: 100%, fit: "contain")) }
  if b.caption != "" { caption(b.caption) }
})

#let cover() = page(header: none, footer: none, margin: 0pt, {
  block(width: 100%, fill: accent, inset: (x: 14mm, top: 16mm, bottom: 12mm), {
    set text(fill: white)
    text(size: 26pt, weight: "bold", "EcoAssist validation report")
    v(0.2em)
    text(size: 14pt, data.run_name)
    v(0.4em)
    text(size: 10pt, "Safe RL eco driver assistant (MPO + ECBF) · model-in-the-loop validation")
    linebreak()
    text(size: 9pt, fill: rgb("#dbe7f3"), "Generated " + data.generated)
  })
  block(inset: (x: 14mm, y: 10mm), width: 100%, {
    text(size: 11pt, weight: "bold", fill: accent, "Requirement verdicts")
    v(0.3em)
    grid(columns: data.counts.len(), column-gutter: 8pt, ..data.counts.map(c => block(
      width: 34mm, inset: 8pt, radius: 4pt, fill: rgb(c.bg),
      text(fill: rgb(c.fg), weight: "bold", { text(size: 8pt, c.status); linebreak(); text(size: 20pt, str(c.n)) }))))
    v(1.2em)
    text(size: 11pt, weight: "bold", fill: accent, "Files of this report")
    v(0.2em)
    for f in data.files [
      - #link(f.name, text(font: mono, f.name)) — #f.text
    ]
  })
})

#cover()
#outline(depth: 2, indent: 1.5em)
#pagebreak()

#for b in data.blocks {
  if b.kind == "heading" {
    let h = heading(level: b.level, numbering: b.numbering, b.text)
    if b.label != none [#h#label(b.label)] else { h }
  } else if b.kind == "para" {
    block(above: 0.5em, below: 0.9em, if b.link != none { link(label(b.link), b.text) } else { b.text })
  } else if b.kind == "caption" {
    caption(b.text)
  } else if b.kind == "note" {
    block(width: 100%, inset: (left: 10pt, y: 6pt), fill: rgb("#f3f7fb"),
          stroke: (left: 3pt + accent), b.text)
  } else if b.kind == "problems" {
    block(width: 100%, inset: (left: 10pt, y: 6pt), fill: rgb("#fff8eb"),
          stroke: (left: 3pt + rgb("#d97706")), {
      strong("Problems while reading the run")
      list(..b.items.map(p => text(fill: error-ink, p)))
    })
  } else if b.kind == "missing" {
    missing(b.text)
  } else if b.kind == "table" {
    report-table(b)
  } else if b.kind == "figure" {
    report-figure(b)
  } else if b.kind == "pagebreak" {
    pagebreak(weak: true)
  } else if b.kind == "appendix" {
    pagebreak(weak: true)
    counter(heading).update(0)
  } else {
    panic("unknown block kind: " + b.kind)
  }
}

#for f in data.attachments {
  pdf.attach(f.name, description: f.text, relationship: "supplement", mime-type: f.mime)
}
