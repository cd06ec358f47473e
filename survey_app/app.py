"""The Streamlit survey app: `streamlit run survey_app/app.py -- --bundle B --db URL` (see `sculpt survey serve`).

Pages: the rater flow at ``/`` and, only when an admin password is configured, ``/admin``.
Each page sets its own layout (centered for raters, wide for the admin); this file sets none, since
a page's layout is not applied in the browser when one was already set in the same run.
"""

import streamlit as st

from survey_app.settings import admin_password

st.set_page_config(page_title="Clay shape survey", initial_sidebar_state="collapsed")

pages = [st.Page("views/rater.py", title="Survey", default=True)]
if admin_password():
    pages.append(st.Page("views/admin.py", title="Admin", url_path="admin"))
st.navigation(pages, position="hidden").run()
