"""The comparison page (index.html, app.js, style.css), installed as the package
``service.static``; served by ``service.page``."""
