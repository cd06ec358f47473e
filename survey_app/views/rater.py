"""Page: the rater flow (consent, instructions, items, thanks), in the centered layout.

Each page sets its own layout, once per run (app.py sets none): in Streamlit 1.68 a page's
``layout`` does not take effect in the browser when app.py already set another one in that run.
"""

import streamlit as st

from survey_app.rater_view import render

st.set_page_config(layout="centered")
render()
