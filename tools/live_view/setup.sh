#!/bin/bash
# Headless screenshot of the live view (docs/live/foxglove_live_view.png) with the prebuilt
# @foxglove/studio-base 1.48.0 web bundle (MPL-2.0; downloaded here, never committed), React 17
# UMD, playwright-core and the Debian chromium (/usr/bin/chromium).
#
#   tools/live_view/setup.sh /tmp/live_view_web          # once: fills the folder (default /tmp/live_view_web)
#   export ROS_LOG_DIR=/tmp/roslog FASTDDS_DEFAULT_PROFILES_FILE=$PWD/config/fastdds.xml ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
#   .venv/bin/robosalmon mission config/scenarios/square_mission.yaml --foxglove --foxglove-port 8785 \
#       --domain-id 77 --realtime --out /tmp/live_view_run --overwrite &  MISSION=$!
#   cp config/foxglove/robosalmon.json /tmp/live_view_web/www/layout.json   # the shipped picture: a copy
#       with "scene": {"transforms": {"showLabel": false, "axisScale": 0.3}} in 3D!scene (no frame labels)
#   python3 -m http.server 8800 --bind 127.0.0.1 --directory /tmp/live_view_web/www &  HTTP=$!
#   sleep 10    # + the 25 s below: about 35 s of run (track, waypoint circle, plots)
#   NODE_PATH=/tmp/live_view_web/node/node_modules node tools/live_view/shot.js \
#       "http://127.0.0.1:8800/?ds=foxglove-websocket&ds.url=ws%3A%2F%2F127.0.0.1%3A8785&layoutUrl=layout.json&layoutId=seed" \
#       docs/live/foxglove_live_view.png 25000
#   kill -INT $MISSION; kill $HTTP
#
# www/ holds index.html + main.js (this folder), the studio-base assets and React; node/ holds
# playwright-core. The one patch: foxglove_bridge (foxglove-sdk) speaks only the WebSocket
# subprotocol foxglove.sdk.v1, the 2023 client asks for foxglove.websocket.v1.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
dir=$(mkdir -p "${1:-/tmp/live_view_web}" && cd "${1:-/tmp/live_view_web}" && pwd)
cd "$dir"
npm pack --silent @foxglove/studio-base@1.48.0 react@17.0.2 react-dom@17.0.2 >/dev/null
rm -rf fsb www && mkdir -p fsb www/assets
tar xzf foxglove-studio-base-1.48.0.tgz -C fsb
tar xzf react-17.0.2.tgz -O package/umd/react.production.min.js > www/react.production.min.js
tar xzf react-dom-17.0.2.tgz -O package/umd/react-dom.production.min.js > www/react-dom.production.min.js
cp -r fsb/package/assets/. www/assets/
sed -i 's/^FoxgloveClient.SUPPORTED_SUBPROTOCOL = "foxglove.websocket.v1";/FoxgloveClient.SUPPORTED_SUBPROTOCOL = "foxglove.sdk.v1";/' \
  www/assets/index.js
grep -q '^FoxgloveClient.SUPPORTED_SUBPROTOCOL = "foxglove.sdk.v1";' www/assets/index.js
cp "$here/index.html" "$here/main.js" www/
npm install --silent --no-audit --no-fund --prefix node playwright-core@1.66.1 >/dev/null
echo "ready: $dir/www (serve it), NODE_PATH=$dir/node/node_modules"
