/* wetdem job page: play the movies of a job's snapshots (service/web/movies_page.py).
 *
 * Each <video data-movie> asks its movie route with HEAD: 202 while the service renders
 * it (ask again after Retry-After), 200 (or a 307 to object storage) when it is there
 * (then it plays). One movie at
 * a time, so that opening a page starts at most one render. Browsers that cannot play
 * H.264 get the GIF instead. An export link (a[data-export]) asks its route the same way
 * when clicked ("preparing …" while 202) and downloads the zip once it answers 200.
 */
(function () {
  "use strict";

  var videos = Array.prototype.slice.call(document.querySelectorAll("video[data-movie]"));

  function stateOf(video) {
    return video.parentNode.querySelector("[data-movie-state]");
  }

  function say(video, text, bad) {
    var s = stateOf(video);
    if (!s) return;
    s.textContent = text;
    s.className = bad ? "movie-state bad" : "movie-state";
  }

  function detail(url) {
    return fetch(url, { credentials: "same-origin", cache: "no-store" })
      .then(function (r) { return r.json(); })
      .then(function (j) { return typeof j.detail === "string" ? j.detail : JSON.stringify(j.detail); })
      .catch(function () { return "HTTP error"; });
  }

  // HEAD, not following a redirect: with object storage a stored output is a 307 to a
  // presigned GET (signed for GET only, on another origin), which the player and the
  // download then follow
  function ask(url) {
    return fetch(url, { method: "HEAD", credentials: "same-origin", cache: "no-store",
                        redirect: "manual" });
  }

  function ready(r) {
    return r.status === 200 || r.type === "opaqueredirect";
  }

  function show(video, url, done) {
    var mp4 = video.canPlayType('video/mp4; codecs="avc1.42E01E"') !== "";
    if (mp4) {
      video.src = url;
      video.setAttribute("data-ready", "1");
      video.play().catch(function () {});   // autoplay may be refused: controls remain
    } else {
      var img = document.createElement("img");
      img.src = video.getAttribute("data-gif");
      img.alt = "movie";
      img.setAttribute("data-ready", "1");
      video.parentNode.replaceChild(img, video);
    }
    done();
  }

  function load(video, done) {
    var mp4 = video.canPlayType('video/mp4; codecs="avc1.42E01E"') !== "";
    var url = mp4 ? video.getAttribute("data-movie") : video.getAttribute("data-gif");
    ask(url)
      .then(function (r) {
        if (ready(r)) {
          say(video, "");
          show(video, url, done);
        } else if (r.status === 202) {
          say(video, "rendering …");
          var wait = parseFloat(r.headers.get("Retry-After") || "2");
          setTimeout(function () { load(video, done); }, 1000 * (wait > 0 ? wait : 2));
        } else {
          detail(url).then(function (d) {
            say(video, "no movie: " + d, true);
            done();
          });
        }
      })
      .catch(function () {
        say(video, "the service cannot be reached", true);
        done();
      });
  }

  function next(k) {
    if (k >= videos.length) return;
    load(videos[k], function () { next(k + 1); });
  }

  function exportState(link, text, bad) {
    var s = link.parentNode.querySelector("[data-export-state]");
    if (!s) return;
    s.textContent = text;
    s.className = bad ? "movie-state bad" : "movie-state";
  }

  function fetchExport(link) {
    var url = link.getAttribute("href");
    ask(url)
      .then(function (r) {
        if (ready(r)) {
          exportState(link, "");
          link.removeAttribute("data-busy");
          link.setAttribute("data-ready", "1");
          var a = document.createElement("a");   // the zip, as a download
          a.href = url;
          a.setAttribute("download", "");
          document.body.appendChild(a);
          a.click();
          a.remove();
        } else if (r.status === 202) {
          exportState(link, "preparing …");
          var wait = parseFloat(r.headers.get("Retry-After") || "2");
          setTimeout(function () { fetchExport(link); }, 1000 * (wait > 0 ? wait : 2));
        } else if (r.status >= 500) {     // reported once: a new click tries again
          link.removeAttribute("data-busy");
          exportState(link, "the export failed (HTTP " + r.status + "); click to try again",
                      true);
        } else {
          link.removeAttribute("data-busy");
          detail(url).then(function (d) { exportState(link, "no export: " + d, true); });
        }
      })
      .catch(function () {
        link.removeAttribute("data-busy");
        exportState(link, "the service cannot be reached", true);
      });
  }

  Array.prototype.forEach.call(document.querySelectorAll("a[data-export]"), function (link) {
    link.addEventListener("click", function (ev) {
      ev.preventDefault();
      if (link.getAttribute("data-busy")) return;
      link.setAttribute("data-busy", "1");
      fetchExport(link);
    });
  });

  next(0);
})();
