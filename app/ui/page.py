"""The UI's page as viser serves it, with one script of ours: a file picked in the page goes to the
server over HTTP in chunks (``POST /api/ui-uploads/{key}``, :mod:`scanqc.app.api.ui_uploads`) instead of
viser's websocket transfer, which holds the whole file in the browser and in the server's memory and
sends it in one stream that blocks the tab's other messages.

The script takes over a file input's ``change`` event (capture phase, before React sees it) only when
the tab's controls carry an upload key (``data-scanqc-upload``, put there by the tab's workspace);
otherwise viser's own upload runs as before, and so it does when the API cannot be reached from the
page at all (the file is handed back to viser's handler). Files picked one after another are sent one
after another. The server drives the tab's progress bar as the chunks arrive; the page retries a chunk
that did not get an answer and resumes where the server says."""

from __future__ import annotations

import gzip
from pathlib import Path

CHUNK_BYTES = 4 * 2**20

SCRIPT = """<script>(() => {
  const CHUNK = %(chunk)d;
  const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
  function toast(text) {
    const el = document.createElement('div');
    el.textContent = text; el.setAttribute('role', 'alert');
    el.style.cssText = 'position:fixed;left:12px;bottom:12px;z-index:99999;background:#c92a2a;color:#fff;' +
      'padding:8px 12px;border-radius:4px;font:13px sans-serif;max-width:40em';
    document.body.appendChild(el); setTimeout(() => el.remove(), 15000);
  }
  async function post(url, body) {
    for (let attempt = 0; ; attempt++) {
      try {
        const r = await fetch(url, {method: 'POST', body, headers: {'Content-Type': 'application/octet-stream'}});
        const answer = await r.json();
        const why = typeof answer.detail === 'string' ? answer.detail : JSON.stringify(answer.detail || r.statusText);
        if (!r.ok) throw Object.assign(new Error(why), {final: true});
        return answer;
      } catch (e) {
        if (e.final || attempt >= 4) throw e;
        await sleep(500 * (attempt + 1));
      }
    }
  }
  async function send(file, t) {
    const base = location.protocol + '//' + location.hostname + ':' + t.apiPort + '/api/ui-uploads/' + t.scanqcUpload;
    const q = '?name=' + encodeURIComponent(file.name) + '&size=' + file.size + '&offset=';
    let offset = 0;
    for (;;) {
      const answer = await post(base + q + offset, file.slice(offset, Math.min(offset + CHUNK, file.size)));
      if (answer.done) return;
      offset = answer.received;
    }
  }
  let queue = Promise.resolve();  // one file after another: a second pick waits for the first
  window.addEventListener('change', (ev) => {
    const input = ev.target;
    if (!(input instanceof HTMLInputElement) || input.type !== 'file' || !input.files || !input.files.length) return;
    if (input.__scanqcPass) { delete input.__scanqcPass; return; }  // handed back to viser's own upload
    const mark = document.querySelector('[data-scanqc-upload]');
    if (!mark) return;
    ev.stopImmediatePropagation();
    const file = input.files[0];
    queue = queue.then(() => send(file, mark.dataset)).then(() => { input.value = ''; }, (e) => {
      if (e.final) { input.value = ''; toast('Upload of ' + file.name + ' refused: ' + e.message); return; }
      // the API cannot be reached from this page (a proxy in between?): viser's websocket upload instead
      input.__scanqcPass = true;
      input.dispatchEvent(new Event('change', {bubbles: true}));
    });
  }, true);
})();</script>"""


def _index() -> bytes:
    import viser

    return (Path(viser.__file__).parent / "client" / "build" / "index.html").read_bytes()


class Page:
    """viser's index.html with the upload script before ``</head>``, plain and gzipped, built once."""

    def __init__(self) -> None:
        html = _index()
        script = (SCRIPT % {"chunk": CHUNK_BYTES}).encode()
        at = html.find(b"</head>")
        self.plain = html[:at] + script + html[at:] if at >= 0 else html + script
        self.gzipped = gzip.compress(self.plain, compresslevel=6)

    def response(self, request):
        """The page for ``/`` and ``/index.html``; None for anything else (viser serves it)."""
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        if request.headers.get("Upgrade") == "websocket" or request.path.partition("?")[0] not in ("/", "/index.html"):
            return None
        zipped = "gzip" in request.headers.get("Accept-Encoding", "")
        body = self.gzipped if zipped else self.plain
        headers = Headers(
            {
                "Content-Type": "text/html; charset=utf-8",
                "Content-Length": str(len(body)),
                "Content-Encoding": "gzip" if zipped else "identity",
                "Cache-Control": "no-store",
            }
        )
        return Response(200, "OK", headers, body)
