// User text (run and study names, path names) on its way into plotly, which
// renders a subset of HTML in legends, titles and hover labels (<a href>,
// <b>, <br>): escaped, it shows as the characters typed.  Plotly decodes
// &amp; &lt; &gt; back into those characters when it draws.

/** `value` as plotly text that shows literally (no markup). */
export function plotText(value) {
  return String(value).replace(/&/g, "&amp;").replace(/</g, "&lt;").replace(/>/g, "&gt;");
}
