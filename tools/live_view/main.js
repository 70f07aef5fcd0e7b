// Minimal host for the prebuilt @foxglove/studio-base 1.48.0 UMD bundle (assets/index.js).
// Query params understood by studio-base itself: ds, ds.url, layoutId, time.
// Extra params of this host: layoutUrl=<json file>  (seeded into layout storage as id "seed";
// use together with layoutId=seed), theme=dark|light, sidebar=1 (keep the left sidebar open).
(async function () {
  const S = window; // UMD exports are copied onto window (root)
  const params = new URLSearchParams(location.search);

  // --- app configuration (in memory) ---
  const values = {
    "telemetry.telemetryEnabled": false,
    "telemetry.crashReportingEnabled": false,
    "ui.open-dialog-startup": false,
    "hideSignInPrompt": true,
    "updates.enabled": false,
    "colorScheme": params.get("theme") || "dark",
  };
  const listeners = {};
  const appConfiguration = {
    get: (k) => values[k],
    set: async (k, v) => { values[k] = v; (listeners[k] || []).forEach((cb) => cb(v)); },
    addChangeListener: (k, cb) => { (listeners[k] = listeners[k] || []).push(cb); },
    removeChangeListener: (k, cb) => { listeners[k] = (listeners[k] || []).filter((x) => x !== cb); },
  };

  // --- layout storage (in memory, optionally seeded from a JSON file) ---
  const store = new Map(); // key ns + "\u0000" + id
  const key = (ns, id) => ns + "\u0000" + id;
  const layoutStorage = {
    list: async (ns) => [...store.entries()].filter(([k]) => k.startsWith(ns + "\u0000")).map(([, v]) => v),
    get: async (ns, id) => store.get(key(ns, id)),
    put: async (ns, layout) => { store.set(key(ns, layout.id), layout); return layout; },
    delete: async (ns, id) => { store.delete(key(ns, id)); },
    importLayouts: async () => {},
  };
  const layoutUrl = params.get("layoutUrl");
  if (layoutUrl) {
    const data = await (await fetch(layoutUrl)).json();
    const id = params.get("layoutId") || "seed";
    store.set(key("local", id), {
      id, name: "Seeded layout", permission: "CREATOR_WRITE",
      baseline: { data, savedAt: new Date().toISOString() }, working: undefined, syncInfo: undefined,
    });
  }

  // Mark the per-panel "open settings" onboarding tooltips as already shown.
  if (params.get("onboarding") !== "1") {
    localStorage.setItem("studio.profile-data", JSON.stringify({
      onboarding: { settingsTooltipShownForPanelTypes: ["3D", "ImageViewPanel", "RawMessages", "Plot", "Image"] },
    }));
  }
  // Start with the left sidebar (data source, topics) closed; sidebar=1 keeps it.
  if (params.get("sidebar") !== "1") {
    localStorage.setItem("fox.workspace", JSON.stringify({ state: { sidebarItem: null }, version: 0 }));
  }
  await S.initI18n();
  const dataSources = [new S.FoxgloveWebSocketDataSourceFactory()];
  const el = React.createElement(S.App, {
    deepLinks: [location.href],
    appConfiguration,
    dataSources,
    layoutStorage,
    extensionLoaders: [],
    enableGlobalCss: true,
    enableLaunchPreferenceScreen: false,
  });
  await S.waitForFonts();
  ReactDOM.render(el, document.getElementById("root"));
})().catch((e) => { console.error("host init failed", e); document.body.insertAdjacentText("beforeend", String(e)); });
