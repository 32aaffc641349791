// The dashboard in real time: opens URL (a scan's panel) in headless Chromium through
// playwright-core, and while the test streams frames to the open scan, records what the live
// panel shows at each of its polls for up to SECONDS: the preview's ETag, frames fused, the
// camera path's points. Prints one JSON object: {polls: [...], changes, error?}.
//   node dashboard_live.mjs WEB_DIR URL SECONDS
const [web, url, seconds] = process.argv.slice(2);
const {chromium} = await import(`${web}/node_modules/playwright-core/index.mjs`);
const browser = await chromium.launch({
  executablePath: '/usr/bin/chromium',
  args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
         '--disable-background-networking', '--disable-component-update', '--disable-sync'],
});
const out = {polls: []};
try {
  const page = await browser.newPage();
  await page.goto(url);
  await page.waitForSelector('#live:not([hidden])', {timeout: 20000});
  const t0 = Date.now();
  while (Date.now() - t0 < Number(seconds) * 1000) {
    await page.waitForTimeout(700);
    out.polls.push(await page.evaluate(() => {
      const live = document.querySelector('#live');
      const img = document.querySelector('img[alt="live normals preview"]');
      return {
        state: live.dataset.state || '',
        fused: Number(live.dataset.fused || 0),
        changes: Number(live.dataset.changes || 0),
        etag: img ? img.dataset.etag || '' : '',
        loaded: img ? img.dataset.loaded || '' : '',
        points: Number(document.querySelector('#live-path').dataset.points || 0),
        figures: document.querySelector('#live-figures').textContent,
      };
    }));
    // Enough once the page showed two different previews at two of its polls.
    const tags = new Set(out.polls.map((p) => p.etag).filter((t) => t));
    if (out.polls.length >= 3 && tags.size >= 2) break;
  }
  out.changes = out.polls.length ? out.polls[out.polls.length - 1].changes : 0;
} catch (e) {
  out.error = String(e);
} finally {
  await browser.close();
}
console.log(JSON.stringify(out));
