// Service worker: keeps the app shell and the wasm core in a cache, so the page loads and
// dead reckoning runs offline. Network first (fresh code when online), cache as fallback;
// the API and the server's endpoints are never cached.
const CACHE = 'tofu-shell-v1';
const SHELL = ['./', 'index.html', 'admin.html', 'css/app.css', 'js/app.js', 'js/map.js', 'js/sensors.js',
  'js/net.js', 'js/log.js', 'js/queue_store.js', 'js/admin.js', 'pkg/tofu_core.js', 'pkg/tofu_core_bg.wasm', 'manifest.webmanifest',
  'icons/icon.svg', 'site-default.json'];

self.addEventListener('install', (ev) => {
  ev.waitUntil(caches.open(CACHE).then((c) => c.addAll(SHELL)).then(() => self.skipWaiting()));
});

self.addEventListener('activate', (ev) => {
  ev.waitUntil(caches.keys()
    .then((keys) => Promise.all(keys.filter((k) => k !== CACHE).map((k) => caches.delete(k))))
    .then(() => self.clients.claim()));
});

self.addEventListener('fetch', (ev) => {
  const url = new URL(ev.request.url);
  // Nor the server's own endpoints: a cached /healthz would hand the page an old Date header,
  // from which it takes the server's clock (net.js learnClock).
  if (ev.request.method !== 'GET' || url.origin !== location.origin || url.pathname.includes('/api/')
    || /\/(healthz|metrics|openapi\.json)$/.test(url.pathname)) return;
  ev.respondWith(fetch(ev.request).then((res) => {
    if (res.ok) { const copy = res.clone(); caches.open(CACHE).then((c) => c.put(ev.request, copy)); }
    return res;
  }).catch(() => caches.match(ev.request, { ignoreSearch: true })
    .then((hit) => hit || (ev.request.mode === 'navigate' ? caches.match('index.html') : Response.error()))));
});
