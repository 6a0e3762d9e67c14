// Open an HTML report in Debian's headless chromium (playwright-core, no browser download)
// and print what a reader would see, as JSON on stdout:
//
//   node check_report.mjs REPORT.html SCREENSHOT.png [CHROMIUM]
//
//   { ready, requests: [url...], consoleErrors: [text...], plots: [{id, traces}],
//     title, tables }
//
// Every request the page makes is recorded (a self-contained report makes one: its own
// file). The browser gets a fresh profile and no background networking; it is closed
// before the script exits.
import { mkdtemp, rm } from "node:fs/promises";
import { tmpdir } from "node:os";
import { join, resolve } from "node:path";
import { pathToFileURL } from "node:url";

import { chromium } from "playwright-core";

const FLAGS = [
  "--headless",
  "--no-sandbox",
  "--disable-gpu",
  "--disable-quic",
  "--no-first-run",
  "--disable-background-networking",
  "--disable-component-update",
  "--disable-sync",
];

async function main([report, screenshot, executable]) {
  if (!report || !screenshot) {
    throw new Error("usage: check_report.mjs REPORT.html SCREENSHOT.png [CHROMIUM]");
  }
  const profile = await mkdtemp(join(tmpdir(), "ompr-chromium-"));
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: executable || process.env.OMPR_CHROMIUM || "/usr/bin/chromium",
    headless: true,
    args: FLAGS,
    viewport: { width: 1280, height: 900 },
    timeout: 60000,
  });
  const requests = [];
  const consoleErrors = [];
  try {
    context.on("request", (request) => requests.push(request.url()));
    const page = context.pages()[0] ?? (await context.newPage());
    page.on("console", (message) => {
      if (message.type() === "error") {
        consoleErrors.push(message.text());
      }
    });
    page.on("pageerror", (error) => consoleErrors.push(`page error: ${error.message}`));
    await page.goto(pathToFileURL(resolve(report)).href, { waitUntil: "load", timeout: 60000 });
    let ready = true;
    try {
      await page.waitForFunction(() => window.OMPR_REPORT_READY === true, null,
        { timeout: 60000 });
    } catch {
      ready = false;
    }
    const seen = await page.evaluate(() => ({
      title: document.title,
      plots: Array.from(document.querySelectorAll(".js-plotly-plot")).map((el) => ({
        id: el.id,
        traces: Array.isArray(el.data) ? el.data.length : -1,
        drawnTraces: el.querySelectorAll(".scatterlayer .trace").length,
      })),
      plotDivs: document.querySelectorAll("div.plot").length,
      tables: document.querySelectorAll("table").length,
    }));
    await page.screenshot({ path: screenshot });
    process.stdout.write(JSON.stringify({ ready, requests, consoleErrors, ...seen }));
  } finally {
    await context.close();
    await rm(profile, { recursive: true, force: true });
  }
}

main(process.argv.slice(2)).catch((error) => {
  process.stderr.write(`check_report: ${error.stack ?? error}\n`);
  process.exit(1);
});
