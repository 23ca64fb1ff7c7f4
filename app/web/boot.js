// OA-NBV operator page, first script (docs/OPERATOR.md). A classic script
// in <head>, run before the page's module (app.js) has loaded:
//
//   1. the server's token (docs/API.md, "Access"): read once from the URL
//      `oanbv serve` printed, kept for this tab only (sessionStorage, so a
//      reload works) and taken out of the address bar, so it does not stay
//      in the history or show on a screen share;
//   2. the two requests the first screen needs (the session's state and
//      its newest plan in compact form) are sent at once, so they travel
//      while app.js is fetched and compiled. app.js takes their responses
//      from window.oanbvBoot the first time it asks for those paths.
(() => {
  const url = new URL(location.href);
  const given = url.searchParams.get('token');
  if (given !== null) {
    sessionStorage.setItem('oanbv.token', given);
    url.searchParams.delete('token');
    history.replaceState(history.state, '', url.pathname + url.search + url.hash);
  }
  const token = sessionStorage.getItem('oanbv.token') || '';
  const headers = token ? { Authorization: 'Bearer ' + token } : {};
  const early = {};
  for (const path of ['/api/state', '/api/plans/current/compact'])
    early[path] = fetch(path, { headers });
  window.oanbvBoot = { token, early };
})();
