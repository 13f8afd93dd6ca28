// Drives the web page in Debian's Chromium: upload a CSV, see its curves, submit,
// watch a tiny calibration on two packings finish live, check the plots and intervals, measure the noise floor,
// save a screenshot.
// usage: node tests/browser/calibration_page.mjs URL API_KEY CSV_FILE SCREENSHOT_PNG
import { chromium } from "playwright-core";

const [url, apiKey, csvFile, screenshot] = process.argv.slice(2);
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"],
});
const fail = async message => { console.error(message); await browser.close(); process.exit(1); };
try {
  const page = await browser.newPage({ viewport: { width: 1400, height: 1100 } });
  page.on("pageerror", error => console.error("page error:", error.message));
  await page.goto(url);
  await page.fill("#api-key", apiKey);
  await page.dispatchEvent("#api-key", "change");
  await page.waitForSelector("#calibrations");

  await page.click("#nav-new");
  await page.waitForSelector("#parameters input[name=free-em_gpa]");
  await page.setInputFiles("#csv-files", csvFile);
  await page.waitForSelector("#preview-stress svg path");
  const sigma3 = await page.inputValue(".sigma3");
  if (sigma3 !== "1") await fail(`σ3 read from the file name: ${sigma3}`);
  await page.uncheck("input[name=free-t_mpa]");
  await page.fill("input[name=max_evaluations]", "3");
  await page.selectOption("select[name=preset]", "tiny");
  await page.fill("input[name=replicates]", "2");
  await page.fill("input[name=name]", "browser test");
  await page.click("#submit-button");
  await page.waitForURL(/#\/calibrations\/\d+$/);

  await page.waitForSelector("body[data-finished=true]", { timeout: 300_000 });
  await page.waitForSelector("#stress-chart svg path");
  const status = await page.textContent("#status-line");
  if (!status.startsWith("succeeded")) await fail(`status line: ${status}`);
  const rows = await page.locator("#evaluations tbody tr").count();
  if (rows !== 3) await fail(`${rows} evaluation rows, expected 3`);
  const r2Paths = await page.locator("#r2-chart svg path").count();
  const curvePaths = await page.locator("#stress-chart svg path").count();
  if (r2Paths < 1 || curvePaths < 2) await fail(`plots not drawn: ${r2Paths} R2 paths, ${curvePaths} curve paths`);
  if (!(await page.textContent("#best")).includes("E (GPa)")) await fail("macro properties missing");
  const bands = await page.locator("#stress-chart svg path.band").count();
  if (bands !== 1) await fail(`${bands} replicate bands on the stress chart, expected 1`);
  await page.waitForSelector("#uncertainty[data-shown=true]");
  const intervals = await page.locator("#uncertainty tbody tr").count();
  if (intervals !== 2) await fail(`${intervals} interval rows, expected 2 (em_gpa, phi_b_deg)`);
  const method = await page.textContent("#uncertainty-method");
  if (!method.startsWith("noise likelihood: the expected floor")) await fail(`interval method: ${method}`);
  await page.waitForFunction(() => document.querySelector("#pairs").naturalWidth > 0, null, { timeout: 30_000 });
  await page.click("#noise-floor");
  await page.waitForSelector("#noise-floor-result[data-finished=true]", { timeout: 300_000 });
  const floor = await page.textContent("#noise-floor-result");
  if (!/succeeded: R2 at the best point .*nudged repeats .*, .*, .*, .*; spread /.test(floor)) await fail(`noise floor: ${floor}`);
  await page.screenshot({ path: screenshot, fullPage: true });
  console.log(`ok: ${status}`);
} catch (error) {
  await fail(error.stack || String(error));
}
await browser.close();
