// ocm view, an exported page: unpack the gzip-compressed data and three.js (base64 in the script
// blocks #ocm-data and #ocm-three, ocm/viewer/page.py), then run three.js and viewer.js (#ocm-viewer)
// as the served page does. Nothing is fetched: the bytes are in this file.
(async function () {
  "use strict";
  async function unpack(id) {
    const el = document.getElementById(id);
    const bin = atob(el.textContent);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i += 1) bytes[i] = bin.charCodeAt(i);
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
    return new Response(stream).text();
  }
  function run(code) {
    const s = document.createElement("script");
    s.textContent = code;
    document.body.appendChild(s);
  }
  try {
    const [three, data] = await Promise.all([unpack("ocm-three"), unpack("ocm-data")]);
    const el = document.getElementById("ocm-data");
    el.textContent = data;
    el.type = "application/json";
    run(three);
    run(document.getElementById("ocm-viewer").textContent);
  } catch (e) {
    document.getElementById("message").textContent =
      `this page could not unpack its data (${e}): it needs a browser with DecompressionStream ` +
      "(Chromium 80, Firefox 113, Safari 16.4 or later)";
  }
})();
