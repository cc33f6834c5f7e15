# Builds the page into ${CMAKE_BINARY_DIR}/web-page (its own folder: the daemon serves every file
# in it by name): `npm ci` (exactly package-lock.json) into
# web/node_modules, then web/build.mjs (esbuild) bundles src/. The daemon serves the result.
set(web_out ${CMAKE_BINARY_DIR}/web-page)
file(GLOB web_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*)
add_custom_command(
  OUTPUT ${CMAKE_CURRENT_SOURCE_DIR}/node_modules/.package-lock.json
  COMMAND ${NPM_EXECUTABLE} ci --no-audit --no-fund --loglevel=error
  WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/package.json ${CMAKE_CURRENT_SOURCE_DIR}/package-lock.json
  COMMENT "web: npm ci (web/package-lock.json)")
add_custom_command(
  OUTPUT ${web_out}/index.html ${web_out}/app.js
  COMMAND ${NODE_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/build.mjs ${web_out}
  WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
  DEPENDS ${web_sources} ${CMAKE_CURRENT_SOURCE_DIR}/build.mjs ${CMAKE_CURRENT_SOURCE_DIR}/node_modules/.package-lock.json
  COMMENT "web: bundling the page into ${web_out}")
add_custom_target(radbake_web ALL DEPENDS ${web_out}/index.html ${web_out}/app.js)
set(RADBAKE_WEB_DIR ${web_out} PARENT_SCOPE)
