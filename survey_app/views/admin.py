"""Page: the password-protected admin view (registered only when a password is configured).

The admin page uses the wide layout (the rater page stays centered): its per-rater and per-item
tables have many columns, cut off in the centered layout at 1300 px. The layout is set here only
(app.py sets none; see views/rater.py).
"""

import streamlit as st

from survey_app.admin_view import render

# the wide layout's side padding (5rem) narrowed, so the per-rater table fits at 1300 px
ADMIN_CSS = "<style>.block-container {padding-left: 1.5rem; padding-right: 1.5rem; max-width: 100%;}</style>"

st.set_page_config(layout="wide")
st.html(ADMIN_CSS)
render()
