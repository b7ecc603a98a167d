# The probe notebook is driven in a real browser by tests/test_browser.py; nbval must not run it a second
# time when the README's `pytest tests notebooks --nbval-lax` collects tests/**/*.ipynb.
collect_ignore_glob = ["*.ipynb"]
