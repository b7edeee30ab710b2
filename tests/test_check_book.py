"""The browser check of the built book (tests/check_book.py) without a browser: what it flags."""

from check_book import pages, problems_in_events, problems_in_report, static_remote_references


def test_remote_scripts_styles_and_fonts_are_flagged_local_ones_are_not(tmp_path):
    (tmp_path / "index.html").write_text(
        '<script src="https://cdn.example.org/mathjax.js"></script>'
        '<link rel="stylesheet" href="//fonts.example.org/a.css">'
        '<script src="_static/local.js"></script><a href="https://example.org">a link is fine</a>')
    (tmp_path / "_static").mkdir()
    (tmp_path / "_static" / "theme.css").write_text(
        "@font-face { src: url('https://fonts.example.org/f.woff2') } .x { background: url(img.png) }")
    found = static_remote_references(tmp_path)
    assert sorted(found) == ["_static/theme.css: refers to https://fonts.example.org/f.woff2",
                             "index.html: refers to //fonts.example.org/a.css",
                             "index.html: refers to https://cdn.example.org/mathjax.js"]
    assert pages(tmp_path) == [tmp_path / "index.html"]


def test_network_requests_and_javascript_errors_are_flagged():
    def request(url):
        return {"method": "Network.requestWillBeSent", "params": {"request": {"url": url}}}

    events = [request("file:///book/index.html"), request("data:video/mp4;base64,AAAA"),
              request("https://cdn.example.org/x.js"),
              {"method": "Runtime.exceptionThrown",
               "params": {"exceptionDetails": {"text": "Uncaught",
                                               "exception": {"description": "SyntaxError: x"}}}},
              {"method": "Runtime.consoleAPICalled",
               "params": {"type": "log", "args": [{"value": "fine"}]}}]
    assert problems_in_events(events) == ["network request: https://cdn.example.org/x.js",
                                          "JavaScript exception: SyntaxError: x"]


def test_untypeset_math_and_broken_media_are_flagged():
    report = {"raw_math": ["the reward \\(r_t\\)"], "untypeset": ["\\(r_t\\)"],
              "math_errors": ["Undefined control sequence \\E"], "broken_images": ["a.png"],
              "broken_videos": ["video 0: readyState 0, error 4"]}
    assert len(problems_in_report(report)) == 5
    assert problems_in_report({key: [] for key in report}) == []
