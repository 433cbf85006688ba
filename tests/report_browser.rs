//! The report page in a real browser: headless Chromium driven through chromedriver
//! (W3C WebDriver, JSON over loopback HTTP). Nothing on the page logs an error, nothing is
//! fetched, every figure shown is drawn, a tab shows its panel and hides the other, and a
//! screenshot of the page is not blank.
//!
//! Needs Debian's `chromium` and `chromium-driver` (.ci/run installs them). Where either
//! is missing the tests say they were skipped and pass, unless `GONIO_REQUIRE_BROWSER`
//! is set (as .ci/run does), when they fail.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use base64::Engine;
use nix::sys::signal::{Signal, killpg};
use nix::unistd::Pid;
use serde_json::{Value, json};

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";
/// The key of a W3C WebDriver element reference.
const ELEMENT: &str = "element-6066-11e4-a52e-4f735466cecf";
/// The fewest figures the report must show, as it opens or through its tabs.
const MIN_FIGURES: usize = 10;

/// Whether the browser is here; if not, says the test was skipped (on the terminal,
/// past the harness's capture), or fails when `GONIO_REQUIRE_BROWSER` is set.
fn browser_present(test: &str) -> bool {
    let missing: Vec<&str> = [CHROMIUM, CHROMEDRIVER]
        .into_iter()
        .filter(|p| !Path::new(p).exists())
        .collect();
    if missing.is_empty() {
        return true;
    }
    let what = missing.join(" and ");
    assert!(
        std::env::var_os("GONIO_REQUIRE_BROWSER").is_none(),
        "{test}: {what} missing and GONIO_REQUIRE_BROWSER is set (apt-get install chromium chromium-driver)"
    );
    let _ = writeln!(
        std::io::stderr(),
        "skipped {test}: {what} missing (apt-get install chromium chromium-driver)"
    );
    false
}

/// chromedriver on a free loopback port with one headless Chromium session. Dropping it
/// (also while a test panics) ends the session, chromedriver and every Chromium process.
struct Browser {
    driver: Child,
    agent: ureq::Agent,
    base: String,
    session: Option<String>,
    /// chromedriver's and Chromium's TMPDIR: their profile and sockets go away with it.
    _tmp: tempfile::TempDir,
}

impl Browser {
    fn start() -> Browser {
        let tmp = tempfile::tempdir().unwrap();
        // A process group of its own, so the Chromium it starts can be ended with it.
        let driver = Command::new(CHROMEDRIVER)
            .arg("--port=0")
            .env("TMPDIR", tmp.path())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .process_group(0)
            .spawn()
            .unwrap_or_else(|e| panic!("{CHROMEDRIVER}: {e}"));
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .proxy(None)
            .timeout_global(Some(Duration::from_secs(60)))
            .build()
            .into();
        let mut b = Browser {
            driver,
            agent,
            base: String::new(),
            session: None,
            _tmp: tmp,
        };
        // "ChromeDriver was started successfully on port 43587." — then keep draining.
        let out = b.driver.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut seen = String::new();
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                let port = line
                    .rsplit_once("on port ")
                    .and_then(|(_, p)| p.trim_end_matches('.').parse::<u16>().ok());
                match port {
                    Some(p) if p != 0 => {
                        let _ = tx.send(Ok(p));
                    }
                    _ => seen.push_str(&format!("{line}\n")),
                }
            }
            let _ = tx.send(Err(seen));
        });
        let port = match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(Ok(p)) => p,
            Ok(Err(seen)) => panic!("chromedriver ended without a port:\n{seen}"),
            Err(_) => panic!("chromedriver said no port within 30 s"),
        };
        b.base = format!("http://127.0.0.1:{port}");
        let ready = Instant::now();
        while !b.call("GET", "/status", None).is_ok_and(|v| v["ready"] == true) {
            assert!(
                ready.elapsed() < Duration::from_secs(20),
                "chromedriver not ready in 20 s"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:loggingPrefs": {"browser": "ALL"},
            "goog:chromeOptions": {
                "binary": CHROMIUM,
                "args": [
                    "--headless=new",
                    "--no-sandbox",            // root in a container
                    "--disable-dev-shm-usage", // a container's small /dev/shm
                    "--disable-gpu",
                    "--window-size=1200,900",
                    "--force-device-scale-factor=1",
                    "--hide-scrollbars",
                ],
            },
        }}});
        let v = b
            .call("POST", "/session", Some(caps))
            .unwrap_or_else(|e| panic!("no Chromium session: {e}"));
        b.session = Some(v["sessionId"].as_str().expect("a session id").to_string());
        b
    }

    /// One WebDriver command; its `value`, or the error it answered.
    fn call(&self, method: &str, path: &str, body: Option<Value>) -> Result<Value, String> {
        let url = format!("{}{path}", self.base);
        let sent = match (method, body) {
            ("GET", _) => self.agent.get(&url).call(),
            ("DELETE", _) => self.agent.delete(&url).call(),
            (_, body) => self
                .agent
                .post(&url)
                .content_type("application/json; charset=utf-8")
                .send(body.unwrap_or_else(|| json!({})).to_string()),
        };
        let mut res = sent.map_err(|e| format!("{method} {path}: {e}"))?;
        let status = res.status().as_u16();
        let text = res
            .body_mut()
            .with_config()
            .limit(256 << 20)
            .read_to_string()
            .map_err(|e| format!("{method} {path}: {e}"))?;
        let v: Value = serde_json::from_str(&text).map_err(|e| format!("{method} {path}: {e}: {text}"))?;
        if status == 200 {
            Ok(v["value"].clone())
        } else {
            Err(format!("{method} {path}: {status} {}", v["value"]))
        }
    }

    /// A command of this session (`rest` after `/session/{id}`); panics on an error.
    fn cmd(&self, method: &str, rest: &str, body: Option<Value>) -> Value {
        let id = self.session.as_deref().unwrap();
        self.call(method, &format!("/session/{id}{rest}"), body)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    fn open(&self, path: &Path) {
        let url = format!("file://{}", path.canonicalize().unwrap().display());
        self.cmd("POST", "/url", Some(json!({ "url": url })));
    }

    fn js(&self, script: &str, args: Value) -> Value {
        self.cmd("POST", "/execute/sync", Some(json!({"script": script, "args": args})))
    }

    /// The browser's console and uncaught errors since the last call.
    fn browser_log(&self) -> Vec<Value> {
        match self.cmd("POST", "/se/log", Some(json!({"type": "browser"}))) {
            Value::Array(entries) => entries,
            other => panic!("the browser log is not a list: {other}"),
        }
    }

    fn screenshot(&self, element: Option<&Value>) -> image::RgbaImage {
        let rest = match element {
            Some(e) => format!("/element/{}/screenshot", e[ELEMENT].as_str().unwrap()),
            None => "/screenshot".to_string(),
        };
        let b64 = self.cmd("GET", &rest, None);
        let png = base64::engine::general_purpose::STANDARD
            .decode(b64.as_str().expect("a base64 screenshot"))
            .expect("the screenshot is base64");
        image::load_from_memory(&png)
            .expect("the screenshot is a PNG")
            .to_rgba8()
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        if let Some(id) = self.session.take() {
            let _ = self.agent.delete(format!("{}/session/{id}", self.base)).call();
        }
        // chromedriver and every Chromium process, whose files are in `_tmp`: no need to
        // wait the second or two Chromium takes to close by itself.
        let _ = killpg(Pid::from_raw(self.driver.id() as i32), Signal::SIGKILL);
        let _ = self.driver.wait();
    }
}

/// (a) Nothing the browser logged is an error: console errors, uncaught exceptions,
/// failed loads.
fn check_console(b: &Browser) -> Result<String, String> {
    let entries = b.browser_log();
    let errors: Vec<String> = entries
        .iter()
        .filter(|e| e["level"] == "SEVERE")
        .map(|e| {
            format!(
                "{} {}",
                e["source"].as_str().unwrap_or("?"),
                e["message"].as_str().unwrap_or("?")
            )
        })
        .collect();
    if errors.is_empty() {
        Ok(format!("no errors among {} log entries", entries.len()))
    } else {
        Err(format!("the browser logged errors:\n  {}", errors.join("\n  ")))
    }
}

/// An `http://` or `https://` value of an attribute other than `xmlns`/`xmlns:*`, or in
/// a CSS `url(` or `@import`.
fn outside_references(html: &str) -> Vec<String> {
    let lower = html.to_ascii_lowercase();
    let mut found = Vec::new();
    for (at, _) in lower.match_indices("http") {
        let rest = &lower[at..];
        if !(rest.starts_with("http://") || rest.starts_with("https://")) {
            continue;
        }
        let before = lower[..at].trim_end_matches([' ', '\t', '\n']);
        let url: String = html[at..]
            .chars()
            .take_while(|c| !matches!(c, '"' | '\'' | ')' | '<' | '>') && !c.is_whitespace())
            .collect();
        let before_quote = before.strip_suffix(['"', '\'']).unwrap_or(before).trim_end();
        if let Some(attr) = before_quote.strip_suffix('=') {
            let name: String = attr
                .trim_end()
                .chars()
                .rev()
                .take_while(|c| c.is_ascii_alphanumeric() || matches!(c, ':' | '-' | '_'))
                .collect::<Vec<_>>()
                .into_iter()
                .rev()
                .collect();
            if name != "xmlns" && !name.starts_with("xmlns:") {
                found.push(format!("{name}=\"{url}\""));
            }
        } else if before_quote.ends_with("url(") || before_quote.ends_with("@import") {
            found.push(format!("url({url})"));
        }
    }
    found
}

/// (b) No request leaves the page: it loaded no resource but `data:` URLs, and no
/// attribute of it names an outside address.
fn check_requests(b: &Browser, html: &str) -> Result<String, String> {
    let loaded = b.js(
        "return performance.getEntriesByType('resource').map(e => e.name)",
        json!([]),
    );
    let loaded: Vec<&str> = loaded
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .filter(|u| !u.starts_with("data:"))
        .collect();
    let outside = outside_references(html);
    if loaded.is_empty() && outside.is_empty() {
        Ok("no resource loaded, no outside address".into())
    } else {
        Err(format!(
            "the page fetched {loaded:?}; its attributes name outside addresses {outside:?}"
        ))
    }
}

/// Every `<figure>` with whether it is shown (no `hidden` ancestor, a box), its size, and
/// its first `<svg>` or `<img>` with the size and, for an image, whether it decoded.
const FIGURES_JS: &str = r#"
const shown = el => !el.closest('[hidden]') && el.checkVisibility();
return Array.from(document.querySelectorAll('figure')).map((f, i) => {
  const r = f.getBoundingClientRect();
  const m = f.querySelector('svg, img');
  const mr = m ? m.getBoundingClientRect() : {width: 0, height: 0};
  const isImg = m && m.tagName.toLowerCase() === 'img';
  return {
    name: f.id ? '#' + f.id : 'figure ' + (i + 1),
    shown: shown(f), w: r.width, h: r.height,
    media: m, tag: m ? m.tagName.toLowerCase() : '', mw: mr.width, mh: mr.height,
    decoded: isImg ? (m.complete && m.naturalWidth > 0) : true,
  };
});
"#;

/// The share of pixels that differ from the most common colour.
fn off_mode_share(img: &image::RgbaImage) -> f64 {
    let mut counts: HashMap<[u8; 4], usize> = HashMap::new();
    for p in img.pixels() {
        *counts.entry(p.0).or_default() += 1;
    }
    let mode = counts.values().copied().max().unwrap_or(0);
    let n = (img.width() * img.height()) as f64;
    if n == 0.0 { 0.0 } else { 1.0 - mode as f64 / n }
}

/// The problem with one shown figure, if any: a box of 10 × 10 px or less, no `<svg>` or
/// `<img>` of over 10 × 10 px in it, an image that did not decode, or one whose pixels,
/// as the browser draws them, are nearly all one colour.
fn figure_problem(b: &Browser, f: &Value) -> Option<String> {
    let name = f["name"].as_str().unwrap();
    let (w, h) = (f["w"].as_f64().unwrap(), f["h"].as_f64().unwrap());
    let (mw, mh) = (f["mw"].as_f64().unwrap(), f["mh"].as_f64().unwrap());
    if w <= 10.0 || h <= 10.0 {
        return Some(format!("{name} is shown with a {w}×{h} box"));
    }
    if f["media"].is_null() {
        return Some(format!("{name} holds no svg or img"));
    }
    if mw <= 10.0 || mh <= 10.0 || f["decoded"] != true {
        return Some(format!("{name}'s {} is {mw}×{mh}, decoded {}", f["tag"], f["decoded"]));
    }
    let share = off_mode_share(&b.screenshot(Some(&f["media"])));
    (share < 0.005).then(|| {
        format!(
            "{name}'s {} is blank: {:.3} % of its pixels differ from its commonest colour",
            f["tag"],
            100.0 * share
        )
    })
}

/// Every tab of the tablists shown, in page order.
const ALL_TABS_JS: &str = r#"
return Array.from(document.querySelectorAll('[role=tablist]'))
  .filter(l => !l.closest('[hidden]') && l.checkVisibility())
  .flatMap(l => Array.from(l.querySelectorAll('[role=tab]')).filter(t => t.closest('[role=tablist]') === l));
"#;

/// (c) Every figure shown is drawn (see `figure_problem`): those shown as the page opens,
/// then those each tab shows when clicked in turn; at least `min` figures drawn in all.
fn check_figures(b: &Browser, min: usize) -> Result<String, String> {
    let mut problems = Vec::new();
    let mut seen = std::collections::HashSet::new();
    // Checks the figures shown now that were not shown before; the number of figures.
    let look = |seen: &mut std::collections::HashSet<usize>, problems: &mut Vec<String>| {
        let figs = b.js(FIGURES_JS, json!([]));
        let figs = figs.as_array().unwrap();
        for (i, f) in figs.iter().enumerate() {
            if f["shown"] == true && seen.insert(i) {
                problems.extend(figure_problem(b, f));
            }
        }
        figs.len()
    };
    let total = look(&mut seen, &mut problems);
    let at_first = seen.len();
    let tabs = b.js(ALL_TABS_JS, json!([]));
    let tabs = tabs.as_array().unwrap();
    let session = b.session.as_deref().unwrap();
    for tab in tabs {
        let id = tab[ELEMENT].as_str().unwrap();
        if let Err(e) = b.call(
            "POST",
            &format!("/session/{session}/element/{id}/click"),
            Some(json!({})),
        ) {
            problems.push(format!("a tab cannot be clicked: {e}"));
            continue;
        }
        look(&mut seen, &mut problems);
    }
    let shown = seen.len();
    let counts = format!(
        "{shown} figures of {total} shown: {at_first} as the page opens, {} more through {} tabs",
        shown - at_first,
        tabs.len()
    );
    if shown < min {
        problems.push(format!("{counts}, fewer than {min}"));
    }
    if problems.is_empty() {
        Ok(format!("{counts}, each drawn"))
    } else {
        Err(problems.join("\n  "))
    }
}

/// The first shown tablist with two tabs or more: its first two tabs, their panels' ids.
const TABLIST_JS: &str = r#"
for (const list of document.querySelectorAll('[role=tablist]')) {
  if (list.closest('[hidden]') || !list.checkVisibility()) continue;
  const tabs = Array.from(list.querySelectorAll('[role=tab]'))
    .filter(t => t.closest('[role=tablist]') === list);
  if (tabs.length >= 2) {
    return {tabs: [tabs[0], tabs[1]], panels: tabs.slice(0, 2).map(t => t.getAttribute('aria-controls'))};
  }
}
return null;
"#;

/// The two tabs' and panels' state: selected, panel found and a tabpanel, hidden (the
/// attribute), and the sizes of the figures the panel shows.
const TABSTATE_JS: &str = r#"
const [tabs, ids] = arguments;
return [0, 1].map(i => {
  const p = ids[i] ? document.getElementById(ids[i]) : null;
  return {
    selected: tabs[i].getAttribute('aria-selected'),
    panel: !!p, role: p ? p.getAttribute('role') : null,
    hidden: p ? p.hasAttribute('hidden') : null, visible: p ? p.checkVisibility() : false,
    figures: p ? Array.from(p.querySelectorAll('figure'))
      .filter(f => !f.closest('[hidden]') && f.checkVisibility())
      .map(f => { const r = f.getBoundingClientRect(); return [r.width, r.height]; }) : [],
  };
});
"#;

/// (d) The tab contract: `[role=tablist]` holds `<button role="tab" aria-controls=ID
/// aria-selected>`, each controlling the `[role=tabpanel]` of that id, the panels of
/// tabs not selected `hidden`. Clicking the second tab of the first tablist shows its
/// panel, with a drawn figure, and hides the first tab's.
fn check_tabs(b: &Browser) -> Result<String, String> {
    let found = b.js(TABLIST_JS, json!([]));
    if found.is_null() {
        return Err("the page has no shown [role=tablist] with two [role=tab] or more yet \
                    (the tab contract: button role=tab aria-controls=PANEL_ID aria-selected, \
                    [role=tabpanel] id=PANEL_ID, unselected panels hidden)"
            .into());
    }
    let ids = &found["panels"];
    let state = |when: &str| -> Result<Vec<Value>, String> {
        let s = b.js(TABSTATE_JS, json!([found["tabs"], ids]));
        let s = s.as_array().unwrap().clone();
        for (i, t) in s.iter().enumerate() {
            if !t["panel"].as_bool().unwrap() || t["role"] != "tabpanel" {
                return Err(format!(
                    "{when}: tab {} controls {}, which is no [role=tabpanel] element (role {})",
                    i + 1,
                    ids[i],
                    t["role"]
                ));
            }
        }
        Ok(s)
    };
    let before = state("before the click")?;
    if before[1]["hidden"] != true {
        return Err(format!(
            "the second tab's panel {} is not hidden before its click",
            ids[1]
        ));
    }
    if before[0]["selected"] != "true" || before[1]["selected"] != "false" {
        return Err(format!(
            "before the click aria-selected is {} and {}, not true and false",
            before[0]["selected"], before[1]["selected"]
        ));
    }
    let tab = found["tabs"][1][ELEMENT].as_str().unwrap();
    b.call(
        "POST",
        &format!("/session/{}/element/{tab}/click", b.session.as_deref().unwrap()),
        Some(json!({})),
    )
    .map_err(|e| format!("the second tab cannot be clicked: {e}"))?;
    let after = state("after the click")?;
    let mut problems = Vec::new();
    if after[1]["hidden"] != false || after[1]["visible"] != true {
        problems.push(format!("its panel {} is still hidden", ids[1]));
    }
    let drawn = after[1]["figures"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|wh| wh[0].as_f64().unwrap() > 10.0 && wh[1].as_f64().unwrap() > 10.0)
        .count();
    if drawn == 0 {
        problems.push(format!("its panel {} shows no figure with a box over 10 px", ids[1]));
    }
    if after[0]["hidden"] != true {
        problems.push(format!("the first tab's panel {} is not hidden", ids[0]));
    }
    if after[0]["selected"] != "false" || after[1]["selected"] != "true" {
        problems.push(format!(
            "aria-selected is {} and {}, not false and true",
            after[0]["selected"], after[1]["selected"]
        ));
    }
    if problems.is_empty() {
        Ok(format!("the second tab showed {} and hid {}", ids[1], ids[0]))
    } else {
        Err(format!("after clicking the second tab: {}", problems.join("; ")))
    }
}

/// (e) A screenshot is not one colour (2 % of its pixels or more differ from the
/// commonest), nor near-white or near-black all over (98 % or more of it).
fn check_screenshot(img: &image::RgbaImage) -> Result<String, String> {
    let n = f64::from(img.width() * img.height());
    let share = |f: &dyn Fn(&[u8; 4]) -> bool| img.pixels().filter(|p| f(&p.0)).count() as f64 / n;
    let white = share(&|p| p[..3].iter().all(|&c| c >= 240));
    let black = share(&|p| p[..3].iter().all(|&c| c <= 15));
    let off = off_mode_share(img);
    let stats = format!(
        "{}×{}: {:.1} % off its commonest colour, {:.1} % near-white, {:.1} % near-black",
        img.width(),
        img.height(),
        100.0 * off,
        100.0 * white,
        100.0 * black
    );
    if off >= 0.02 && white < 0.98 && black < 0.98 {
        Ok(stats)
    } else {
        Err(format!("the screenshot looks blank: {stats}"))
    }
}

/// A loopback HTTP server answering a few requests with `png`; its port.
fn serve_png(png: Vec<u8>) -> u16 {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    std::thread::spawn(move || {
        for mut s in listener.incoming().take(4).map_while(Result::ok) {
            let _ = s.set_read_timeout(Some(Duration::from_secs(5)));
            let _ = std::io::Read::read(&mut s, &mut [0; 8192]);
            let head = format!(
                "HTTP/1.1 200 OK\r\nContent-Type: image/png\r\nContent-Length: {}\r\n\
                 Access-Control-Allow-Origin: *\r\nConnection: close\r\n\r\n",
                png.len()
            );
            let _ = s.write_all(head.as_bytes()).and_then(|()| s.write_all(&png));
        }
    });
    port
}

/// A report of the clean golden session with three models fitted both ways.
fn report(tmp: &Path) -> std::path::PathBuf {
    let s = crate::report::clean(tmp);
    for args in [
        &["fit", "--models", "silk-ward,lambert,phong", "--mode", "both"][..],
        &["report"][..],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_gonio"))
            .args(args)
            .arg(&s)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    s.join("report/index.html")
}

#[test]
fn the_report_page_in_chromium_logs_no_error_loads_nothing_and_draws_every_figure() {
    if !browser_present("the_report_page_in_chromium") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let page = report(tmp.path());
    let html = std::fs::read_to_string(&page).unwrap();
    let b = Browser::start();
    b.open(&page);
    let timed = |f: &dyn Fn() -> Result<String, String>| {
        let t = Instant::now();
        (f(), t.elapsed())
    };
    // The screenshot and the tabs as the page opens; the console and the requests after
    // every click, so that what the clicks loaded or logged counts too.
    let e = timed(&|| {
        let shot = b.screenshot(None);
        let _ = shot.save(Path::new(env!("CARGO_TARGET_TMPDIR")).join("report-browser.png"));
        check_screenshot(&shot)
    });
    let d = timed(&|| check_tabs(&b));
    let c = timed(&|| check_figures(&b, MIN_FIGURES));
    let bb = timed(&|| check_requests(&b, &html));
    let a = timed(&|| check_console(&b));
    let results = [
        ("a. console", a),
        ("b. requests", bb),
        ("c. figures", c),
        ("d. tabs", d),
        ("e. screenshot", e),
    ];
    let mut failed = Vec::new();
    for (what, (r, took)) in &results {
        match r {
            Ok(m) => {
                let _ = writeln!(std::io::stderr(), "report page {what}: ok ({took:.2?}), {m}");
            }
            Err(m) => failed.push(format!("{what}: {m}")),
        }
    }
    assert!(failed.is_empty(), "the report page in Chromium:\n{}", failed.join("\n"));
}

/// A page that breaks (a), (b) and (c) on purpose, a page whose tabs keep (d) and the
/// same page with inert tabs, and blank screenshots: each check must tell.
#[test]
fn the_browser_checks_catch_a_thrown_error_a_load_a_blank_figure_and_inert_tabs() {
    let (white, black) = (
        image::RgbaImage::from_pixel(200, 100, image::Rgba([255, 255, 255, 255])),
        image::RgbaImage::from_pixel(200, 100, image::Rgba([0, 0, 0, 255])),
    );
    let mut half = white.clone();
    for y in 0..50 {
        for x in 0..200 {
            half.put_pixel(x, y, image::Rgba([20, 90, 200, 255]));
        }
    }
    assert!(check_screenshot(&white).is_err() && check_screenshot(&black).is_err());
    check_screenshot(&half).unwrap();
    let doc = r#"<svg xmlns="http://www.w3.org/2000/svg"><a href="http://x.invalid/">x</a></svg><p style="background:url( https://y.invalid/i.png)"></p><style>@import "http://z.invalid/s.css";</style><p>see http://w.invalid/</p>"#;
    assert_eq!(
        outside_references(doc),
        [
            "href=\"http://x.invalid/\"",
            "url(https://y.invalid/i.png)",
            "url(http://z.invalid/s.css)"
        ]
    );
    if !browser_present("the_browser_checks_catch") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    image::RgbaImage::from_fn(40, 40, |x, _| {
        image::Rgba([200, 30, if x < 20 { 30 } else { 230 }, 255])
    })
    .save(tmp.path().join("dot.png"))
    .unwrap();
    let port = serve_png(std::fs::read(tmp.path().join("dot.png")).unwrap());
    let bad = tmp.path().join("bad.html");
    // The script's fetch spells no address an attribute could hold: only the browser sees it.
    let bad_html = r#"<!DOCTYPE html>
<html><head><meta charset="utf-8"/><title>broken on purpose</title></head><body>
<p><a href="https://example.invalid/">an outside address, never followed</a></p>
<figure id="blank"><svg xmlns="http://www.w3.org/2000/svg" width="400" height="300"></svg></figure>
<figure id="drawn"><img src="dot.png" width="40" height="40" alt="a file beside the page"/></figure>
<script>
const i = new Image();
i.onload = i.onerror = () => { document.title = 'fetched'; };
i.src = ['http:', '', '127.0.0.1:PORT', 'fetched.png'].join('/');
</script>
<script>throw new Error("deliberate self-check error")</script>
</body></html>"#
        .replace("PORT", &port.to_string());
    std::fs::write(&bad, &bad_html).unwrap();
    let tabs = tmp.path().join("tabs.html");
    std::fs::write(
        &tabs,
        r#"<!DOCTYPE html>
<html><head><meta charset="utf-8"/><title>tabs</title></head><body>
<div role="tablist">
<button role="tab" id="t1" aria-controls="p1" aria-selected="true">one</button>
<button role="tab" id="t2" aria-controls="p2" aria-selected="false">two</button>
</div>
<div role="tabpanel" id="p1"><figure><svg xmlns="http://www.w3.org/2000/svg" width="300" height="200"><rect x="10" y="10" width="150" height="100" fill="teal"/></svg></figure></div>
<div role="tabpanel" id="p2" hidden=""><figure><svg xmlns="http://www.w3.org/2000/svg" width="300" height="200"><circle cx="100" cy="100" r="80" fill="navy"/></svg></figure></div>
<script>
if (location.search !== '?inert') for (const t of document.querySelectorAll('[role=tab]')) t.addEventListener('click', () => {
  for (const u of document.querySelectorAll('[role=tab]')) {
    u.setAttribute('aria-selected', String(u === t));
    document.getElementById(u.getAttribute('aria-controls')).hidden = u !== t;
  }
});
</script>
</body></html>"#,
    )
    .unwrap();

    let b = Browser::start();
    b.open(&bad);
    let t = Instant::now();
    while b.js("return document.title", json!([])) != "fetched" {
        assert!(t.elapsed() < Duration::from_secs(10), "the page's fetch did not end");
        std::thread::sleep(Duration::from_millis(20));
    }
    let a = check_console(&b).expect_err("a thrown error is logged");
    assert!(a.contains("deliberate self-check error"), "{a}");
    let r = check_requests(&b, &bad_html).expect_err("the fetch and the outside link are seen");
    let fetched = format!("[\"http://127.0.0.1:{port}/fetched.png\"]");
    assert!(
        r.contains(&fetched) && r.contains("[\"href=\\\"https://example.invalid/\\\"\"]"),
        "{r}"
    );
    let c = check_figures(&b, 1).expect_err("the empty svg is blank");
    assert!(
        c.contains("#blank") && !c.contains("#drawn") && !c.contains("fewer"),
        "{c}"
    );

    b.open(&tabs);
    let d = check_tabs(&b);
    assert!(d.is_ok(), "working tabs: {d:?}");
    let c = check_figures(&b, 2).unwrap();
    assert!(
        c.starts_with("2 figures of 2 shown: 1 as the page opens, 1 more through 2 tabs"),
        "{c}"
    );
    check_console(&b).unwrap();
    let url = format!("file://{}?inert", tabs.canonicalize().unwrap().display());
    b.cmd("POST", "/url", Some(json!({ "url": url })));
    let d = check_tabs(&b).expect_err("inert tabs");
    assert!(d.contains("still hidden"), "{d}");
    let c = check_figures(&b, 2).expect_err("inert tabs show one figure");
    assert!(c.contains("fewer than 2"), "{c}");
}
